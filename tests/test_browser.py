"""A real browser: JupyterLab in headless Chromium runs lesson 01 and its slider redraws the BEV.

Starts JupyterLab on a free loopback port over a temporary copy of `lessons/`, opens
lesson 01 with Playwright driving Debian's Chromium, runs all cells from the Run menu,
moves the lesson's first slider with the keyboard and asserts that the figure in that
cell's output area changed (screenshots before and after).

Skips, with the reason, when Chromium or Playwright is missing, unless
INTERFUSER_REQUIRE_BROWSER=1 (set by .ci/run), in which case it fails.
"""
from __future__ import annotations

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
    env = dict(os.environ, INTERFUSER_FAST="1", JUPYTER_CONFIG_DIR=str(state / "config"),
               JUPYTER_RUNTIME_DIR=str(state / "runtime"), JUPYTERLAB_WORKSPACES_DIR=str(state / "workspaces"))
    log = open(tmp_path / "jupyter.log", "w")
    proc = subprocess.Popen(
        [str(jupyter), "lab", "--no-browser", f"--port={port}", f"--IdentityProvider.token={token}",
         "--ServerApp.ip=127.0.0.1", f"--notebook-dir={notebooks}", "--ServerApp.open_browser=False",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
         "--LabApp.news_url=", f"--LabApp.workspaces_dir={state / 'workspaces'}",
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


def _wait_changed(locator, before: bytes, timeout_s: float) -> bytes:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        time.sleep(1.0)
        after = _screenshot(locator, 10.0)
        if after is not None and after != before:
            # Let the redraw settle: take a second screenshot a moment later.
            time.sleep(1.0)
            return _screenshot(locator, 10.0) or after
    return before


class _Budget:
    """What is left of TOTAL_S: each wait gets min(its own limit, the rest), so the test stays bounded."""

    def __init__(self, total_s: float):
        self.end = time.monotonic() + total_s

    def ms(self, limit_s: float) -> float:
        left = self.end - time.monotonic()
        if left <= 1.0:
            pytest.fail(f"the browser test ran out of its {TOTAL_S:.0f} s budget")
        return min(limit_s, left) * 1000.0


def test_lesson01_slider_redraws_the_bev_in_jupyterlab(jupyter_lab, tmp_path):
    from playwright.sync_api import sync_playwright

    base, token = jupyter_lab
    budget = _Budget(TOTAL_S - SERVER_START_S)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(budget.ms(RUN_ALL_S))
            page.goto(f"{base}/lab/tree/{LESSON}?token={token}")
            page.wait_for_selector(".jp-NotebookPanel .jp-Cell", timeout=budget.ms(SERVER_START_S))
            page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']",
                                   timeout=budget.ms(SERVER_START_S))
            time.sleep(2.0)  # the kernel reports idle a moment before the notebook accepts commands
            # Run all cells from the Run menu, as a learner would.
            page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
            page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()

            slider = page.locator(".widget-slider .noUi-handle").first
            try:
                slider.wait_for(state="attached", timeout=budget.ms(RUN_ALL_S))
            except Exception:
                page.screenshot(path=str(tmp_path / "no_slider.png"))
                raise
            cell = page.locator(".jp-CodeCell", has=page.locator(".widget-slider")).first
            cell.scroll_into_view_if_needed()
            figure = cell.locator(".jp-OutputArea-output img").first
            figure.wait_for(state="visible", timeout=budget.ms(RUN_ALL_S))
            time.sleep(1.0)
            # The figure only: the slider's own value label changes too, and must not count.
            area = figure
            before = area.screenshot()
            (tmp_path / "before.png").write_bytes(before)

            slider.focus()
            for _ in range(3):
                page.keyboard.press("ArrowRight")
            after = _wait_changed(area, before, budget.ms(REDRAW_S) / 1000.0)
            (tmp_path / "after.png").write_bytes(after)
            assert after != before, f"the figure did not change after moving the slider (screenshots in {tmp_path})"
        finally:
            browser.close()


def test_missing_browser_skips_unless_required(monkeypatch, tmp_path):
    import _pytest.outcomes

    monkeypatch.setattr(sys.modules[__name__], "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.delenv("INTERFUSER_REQUIRE_BROWSER", raising=False)
    with pytest.raises(_pytest.outcomes.Skipped, match="no-chromium not found"):
        _require_or_skip()
    monkeypatch.setenv("INTERFUSER_REQUIRE_BROWSER", "1")
    with pytest.raises(_pytest.outcomes.Failed, match="INTERFUSER_REQUIRE_BROWSER=1"):
        _require_or_skip()
