"""A real browser: JupyterLab in headless Chromium runs lesson 01 and its slider redraws the BEV.

Starts JupyterLab on a free loopback port over a temporary copy of `lessons/`, opens
lesson 01 with Playwright driving Debian's Chromium, runs all cells from the Run menu,
moves the lesson's first slider with the keyboard and asserts that the figure in that
cell's output area changed (screenshots before and after).

Skips, with the reason, when Chromium or Playwright is missing, unless
INTERFUSER_REQUIRE_BROWSER=1 (set by .ci/run), in which case it fails.

Besides the redraw, every widget test checks what a learner would see (`_assert_learner_sees_no_flaw`):
no slider label cut off, no cell that printed an error or a warning, and no JupyterLab toast (the news
question is switched off by the overrides that `make lab` writes, interfuser_lite/course/lab.py; the
fixture starts JupyterLab with the same overrides and flags).

The fixture and the shared steps (_browser_page, _open_lesson, _click_run_all_cells, _widget_cell,
_move_slider_and_capture, ...) are imported by the other lessons' browser tests (test_browser_lessonNN.py).
"""
from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from interfuser_lite.course import lab

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
LESSON = "01_lidar_bev.ipynb"
SERVER_START_S = 60.0   # [s] JupyterLab start on a busy 2-core machine
RUN_ALL_S = 100.0       # [s] all cells of lesson 01 (fast mode) plus the first widget render
REDRAW_S = 40.0         # [s] the slider's redraw
TOTAL_S = 170.0         # [s] the whole test, server start included: every wait takes what is left of it

pytestmark = pytest.mark.browser


def _missing_browser() -> str | None:
    if not CHROMIUM.exists():
        return f"{CHROMIUM} not found (apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed"
    return None


def _require_or_skip() -> None:
    reason = _missing_browser()
    if reason is None:
        return
    if os.environ.get("INTERFUSER_REQUIRE_BROWSER") == "1":
        pytest.fail(f"INTERFUSER_REQUIRE_BROWSER=1 but {reason}")
    pytest.skip(reason)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def jupyter_lab(tmp_path):
    """A JupyterLab server over a copy of lessons/; yields (base_url, token)."""
    _require_or_skip()
    notebooks = tmp_path / "notebooks"
    shutil.copytree(REPO / "lessons", notebooks)
    port, token = _free_port(), secrets.token_hex(16)
    jupyter = Path(sys.executable).with_name("jupyter")
    state = tmp_path / "jupyter"
    # The overrides as `make lab` writes them (the same command), into this server's own settings folder.
    subprocess.run([sys.executable, "-m", "interfuser_lite.course.lab", f"--settings-dir={state / 'app_settings'}"],
                   check=True, capture_output=True)
    env = dict(os.environ, INTERFUSER_FAST="1", JUPYTER_CONFIG_DIR=str(state / "config"),
               JUPYTER_RUNTIME_DIR=str(state / "runtime"), JUPYTERLAB_WORKSPACES_DIR=str(state / "workspaces"))
    log = open(tmp_path / "jupyter.log", "w")
    proc = subprocess.Popen(
        [str(jupyter), "lab", "--no-browser", f"--port={port}", f"--IdentityProvider.token={token}",
         "--ServerApp.ip=127.0.0.1", f"--notebook-dir={notebooks}", "--ServerApp.open_browser=False",
         *lab.SERVER_FLAGS, f"--LabApp.app_settings_dir={state / 'app_settings'}",
         f"--LabApp.workspaces_dir={state / 'workspaces'}",
         f"--LabApp.user_settings_dir={state / 'settings'}", "--LabApp.extension_manager=readonly",
         *(["--allow-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else [])],
        stdout=log, stderr=subprocess.STDOUT, env=env, cwd=notebooks)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2).read()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    log.flush()
                    pytest.fail("JupyterLab did not start:\n" + (tmp_path / "jupyter.log").read_text()[-3000:])
                time.sleep(0.5)
        yield base, token
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        log.close()


def _screenshot(locator, timeout_s: float) -> bytes | None:
    """A screenshot of the element, or None while it is being replaced (the redraw clears it)."""
    from playwright.sync_api import Error

    try:
        return locator.screenshot(timeout=timeout_s * 1000)
    except Error:
        return None


def _keep_screenshot(locator, path: Path) -> bytes:
    """A screenshot of the element, also written to `path`."""
    shot = locator.screenshot()
    path.write_bytes(shot)
    return shot


def _wait_for_new_figure(locator, before: bytes, timeout_s: float, poll_s: float = 1.0) -> tuple[bytes, float | None]:
    """Poll screenshots every poll_s until the figure differs from `before`: (settled screenshot, seconds until
    the first different one), or (before, None) when it did not change within timeout_s."""
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        time.sleep(poll_s)
        now = _screenshot(locator, 10.0)
        if now is not None and now != before:
            latency = time.monotonic() - start
            time.sleep(1.0)  # let the redraw settle, then keep the final picture
            return _screenshot(locator, 10.0) or now, latency
    return before, None


class _Budget:
    """What is left of TOTAL_S: each wait gets min(its own limit, the rest), so the test stays bounded."""

    def __init__(self, total_s: float):
        self.end = time.monotonic() + total_s

    def ms(self, limit_s: float) -> float:
        left = self.end - time.monotonic()
        if left <= 1.0:
            pytest.fail(f"the browser test ran out of its {TOTAL_S:.0f} s budget")
        return min(limit_s, left) * 1000.0


@contextlib.contextmanager
def _browser_page(default_timeout_ms: float):
    """A page of headless Chromium (Playwright), closed on the way out; its waits default to default_timeout_ms."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(default_timeout_ms)
            yield page
        finally:
            browser.close()


def _open_lesson(page, jupyter_lab, lesson: str, budget: _Budget) -> None:
    """Open the lesson in JupyterLab and wait until its kernel is idle and the notebook accepts commands."""
    base, token = jupyter_lab
    page.goto(f"{base}/lab/tree/{lesson}?token={token}")
    page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=budget.ms(SERVER_START_S))
    page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=budget.ms(SERVER_START_S))
    time.sleep(2.0)  # the kernel reports idle a moment before the notebook accepts commands


def _click_run_all_cells(page) -> None:
    """Run > Run All Cells from the menu bar, as a learner would."""
    page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
    page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()


def _widget_cell(page, budget: _Budget, limit_s: float, failure_png: Path, slider_text: str | None = None,
                 figure_css: str = ".jp-OutputArea-output img"):
    """Wait for the widget cell that Run All draws: the first code cell with a slider (one labelled
    `slider_text` when given), scrolled into view, and its figure (`figure_css`) visible. Returns
    (cell, the slider's handle, figure); a screenshot of the page goes to failure_png when either does not come."""
    slider_of = page.locator(".widget-slider", has_text=slider_text) if slider_text else page.locator(".widget-slider")
    cell = page.locator(".jp-CodeCell", has=slider_of).first
    figure = cell.locator(figure_css).first
    try:
        cell.wait_for(state="attached", timeout=budget.ms(limit_s))
        cell.scroll_into_view_if_needed()
        figure.wait_for(state="visible", timeout=budget.ms(limit_s))
    except Exception:
        page.screenshot(path=str(failure_png))
        raise
    slider = cell.locator(".widget-slider", has_text=slider_text) if slider_text else cell.locator(".widget-slider")
    return cell, slider.locator(".noUi-handle").first, figure


def _move_slider_and_capture(page, slider, figure, tmp_path: Path, budget: _Budget, redraw_s: float,
                             poll_s: float = 1.0, presses: int = 3) -> tuple[bytes, bytes, float | None]:
    """Screenshot the figure (before.png), press ArrowRight `presses` times on the focused slider, and wait
    up to redraw_s for a different figure (after.png). Returns (before, after, seconds until the new figure,
    None when it did not change)."""
    time.sleep(1.0)
    # The figure only: the slider's own value label changes too, and must not count.
    before = _keep_screenshot(figure, tmp_path / "before.png")
    slider.focus()
    for _ in range(presses):
        page.keyboard.press("ArrowRight")
    after, latency_s = _wait_for_new_figure(figure, before, budget.ms(redraw_s) / 1000.0, poll_s=poll_s)
    (tmp_path / "after.png").write_bytes(after)
    return before, after, latency_s


# Labels cut off by their box: ipywidgets clips a description wider than its 80 px with an ellipsis.
_TRUNCATED_LABELS_JS = """(cell) => [...cell.querySelectorAll('.widget-label')]
    .filter(l => l.offsetParent !== null && l.scrollWidth > l.clientWidth)
    .map(l => `${l.textContent.trim()} (${l.scrollWidth} px in ${l.clientWidth} px)`)"""
# Every output of the page that is an error or went to stderr (warnings, tracebacks), with its cell's first line.
_ERROR_OUTPUTS_JS = """() => [...document.querySelectorAll(
        '[data-mime-type="application/vnd.jupyter.stderr"], [data-mime-type="application/vnd.jupyter.error"]')]
    .map(o => { const cell = o.closest('.jp-Cell');
                const line = cell && cell.querySelector('.cm-line');
                const text = o.textContent.trim().slice(0, 300);
                return `cell "${line ? line.textContent.slice(0, 60) : '?'}": ${text}`; })"""
_TOASTS_JS = "() => [...document.querySelectorAll('.Toastify__toast')].map(t => t.textContent.trim())"
# Run All has finished: no cell waits or runs ([*]) and the kernel is idle.
_RUN_ALL_DONE_JS = """() => document.querySelector(".jp-Notebook-ExecutionIndicator[data-status='idle']") !== null
    && ![...document.querySelectorAll('.jp-InputPrompt')].some(p => p.textContent.includes('*'))"""


def _wait_for_run_all_to_finish(page, budget: _Budget, limit_s: float) -> None:
    """Wait until no cell of the notebook is queued or running (the whole of Run All has run)."""
    time.sleep(1.0)   # the last cell's prompt turns from [*] to its number a moment after the kernel is idle
    page.wait_for_function(_RUN_ALL_DONE_JS, polling=250, timeout=budget.ms(limit_s))


def _assert_learner_sees_no_flaw(page, cell, tmp_path: Path) -> None:
    """What a learner sees, after Run All has finished: every label of the widget cell `cell` is shown in
    full, no cell printed an error or a warning, and no toast (the news question) covers the page.
    Saves the page as learner_view.png in tmp_path first."""
    page.screenshot(path=str(tmp_path / "learner_view.png"), full_page=False)
    truncated = cell.evaluate(_TRUNCATED_LABELS_JS)
    assert not truncated, f"slider labels cut off: {truncated} (screenshot {tmp_path / 'learner_view.png'})"
    errors = page.evaluate(_ERROR_OUTPUTS_JS)
    assert not errors, "cells printed an error or a warning:\n" + "\n".join(errors)
    toasts = page.evaluate(_TOASTS_JS)
    assert not toasts, f"JupyterLab shows a toast over the lesson: {toasts}"


def test_lesson01_slider_redraws_the_bev_in_jupyterlab(jupyter_lab, tmp_path):
    budget = _Budget(TOTAL_S - SERVER_START_S)
    with _browser_page(budget.ms(RUN_ALL_S)) as page:
        _open_lesson(page, jupyter_lab, LESSON, budget)
        _click_run_all_cells(page)
        _, slider, figure = _widget_cell(page, budget, RUN_ALL_S, tmp_path / "no_slider.png")
        before, after, _ = _move_slider_and_capture(page, slider, figure, tmp_path, budget, REDRAW_S)
        assert after != before, f"the figure did not change after moving the slider (screenshots in {tmp_path})"
        _wait_for_run_all_to_finish(page, budget, RUN_ALL_S)
        _assert_learner_sees_no_flaw(page, page.locator(".jp-CodeCell", has=page.locator(".widget-slider")).first,
                                     tmp_path)


def test_missing_browser_skips_unless_required(monkeypatch, tmp_path):
    import _pytest.outcomes

    monkeypatch.setattr(sys.modules[__name__], "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.delenv("INTERFUSER_REQUIRE_BROWSER", raising=False)
    with pytest.raises(_pytest.outcomes.Skipped, match="no-chromium not found"):
        _require_or_skip()
    monkeypatch.setenv("INTERFUSER_REQUIRE_BROWSER", "1")
    with pytest.raises(_pytest.outcomes.Failed, match="INTERFUSER_REQUIRE_BROWSER=1"):
        _require_or_skip()


def test_make_lab_switches_the_news_and_update_checks_off():
    """The Makefile's lab target writes the overrides and passes the server flags that the fixture uses,
    and the overrides are valid settings of the installed JupyterLab's notification plugin."""
    import jsonschema

    recipe = (REPO / "Makefile").read_text().split("\nlab:", 1)[1].split("\n\n", 1)[0]
    assert "-m interfuser_lite.course.lab" in recipe, "make lab no longer writes JupyterLab's overrides"
    for flag in lab.SERVER_FLAGS:
        assert flag in recipe, f"make lab lost the flag {flag}"
    plugin, _, name = lab.NOTIFICATION_PLUGIN.partition(":")
    schema_file = Path(sys.prefix, "share/jupyter/lab/schemas", plugin, f"{name}.json")
    schema = json.loads(schema_file.read_text())
    jsonschema.validate(lab.OVERRIDES[lab.NOTIFICATION_PLUGIN], schema)
    assert schema["properties"]["fetchNews"]["default"] == "none", "JupyterLab no longer asks by default: recheck"
    from jupyterlab.commands import get_app_dir

    # The folder make lab writes to is the one this JupyterLab reads its overrides from (app_settings_dir).
    assert lab.settings_dir() == Path(get_app_dir()) / "settings"


def test_lab_overrides_keep_other_settings(tmp_path):
    (tmp_path / "overrides.json").write_text(json.dumps({
        "@jupyterlab/apputils-extension:themes": {"theme": "JupyterLab Dark"},
        lab.NOTIFICATION_PLUGIN: {"doNotDisturbMode": True, "fetchNews": "true"}}))
    written = json.loads(lab.write_overrides(tmp_path).read_text())
    assert written["@jupyterlab/apputils-extension:themes"] == {"theme": "JupyterLab Dark"}
    assert written[lab.NOTIFICATION_PLUGIN] == {"doNotDisturbMode": True, "fetchNews": "false",
                                                "checkForUpdates": False}
    assert lab.settings_dir("/x") == Path("/x/share/jupyter/lab/settings")
    (tmp_path / "overrides.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON.*fix or delete"):
        lab.write_overrides(tmp_path)
