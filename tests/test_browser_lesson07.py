"""A real browser: lesson 07's threshold2 slider redraws the decoded boxes and the F1 readout.

JupyterLab over a temporary copy of `lessons/` (the fixture of tests/test_browser.py), headless
Chromium through Playwright: run all cells of lesson 07 from the Run menu, move the
threshold2 slider with the keyboard, and assert that the figure AND the F1 readout over the
sample's frames change. The widget only decodes stored maps and draws (the model ran once,
earlier in the notebook), so the redraw should come back within about a second: the test
measures the latency of each move, from the key press to the new readout and figure in the
page, and prints it. Its assertion is looser than that (REDRAW_S), as a loaded CI machine
must not fail it; the printed figure is the measurement.
"""
from __future__ import annotations

import re
import statistics
import time

import pytest
from test_browser import CHROMIUM, CHROMIUM_ARGS, SERVER_START_S, _Budget, jupyter_lab  # noqa: F401

LESSON = "07_decoding.ipynb"
RUN_ALL_S = 120.0      # [s] all cells of lesson 07 (the model over 100 frames) plus the first widget render
REDRAW_S = 15.0        # [s] the most one slider move may take on a loaded machine (expected: about 1 s)
MIN_MOVES = 3          # slider steps of 0.05 timed (the median is the reported latency)
MAX_MOVES = 6          # steps tried until the F1 value itself has changed
TOTAL_S = 240.0        # [s] the whole test, server start included

pytestmark = pytest.mark.browser

# In the widget cell: the readout line printed by the callback and the figure it drew.
_STATE_JS = """(cell) => {
    const pre = [...cell.querySelectorAll('.widget-output pre, .jp-OutputArea-output pre')]
        .map(p => p.textContent).find(t => t.includes('F1'));
    const img = cell.querySelector('.widget-output img') || cell.querySelector('.jp-OutputArea-output img');
    return {text: pre || null, src: img ? img.getAttribute('src') : null};
}"""
_CHANGED_JS = """([cell, text, src]) => {
    const pre = [...cell.querySelectorAll('.widget-output pre, .jp-OutputArea-output pre')]
        .map(p => p.textContent).find(t => t.includes('F1'));
    const img = cell.querySelector('.widget-output img') || cell.querySelector('.jp-OutputArea-output img');
    return pre && img && pre !== text && img.getAttribute('src') && img.getAttribute('src') !== src;
}"""


def _f1(text: str) -> str:
    match = re.search(r"F1 (\d+\.\d+)", text)
    assert match, f"no F1 value in the readout {text!r}"
    return match.group(1)


def test_lesson07_threshold2_slider_changes_figure_and_f1(jupyter_lab, tmp_path):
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
            page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
            page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()

            # The widget cell: the one whose sliders include threshold2.
            cell = page.locator(".jp-CodeCell", has=page.locator(".widget-slider", has_text="threshold2")).first
            try:
                cell.wait_for(state="attached", timeout=budget.ms(RUN_ALL_S))
                cell.locator(".widget-output img, .jp-OutputArea-output img").first.wait_for(
                    state="visible", timeout=budget.ms(RUN_ALL_S))
            except Exception:
                page.screenshot(path=str(tmp_path / "no_widget.png"))
                raise
            cell.scroll_into_view_if_needed()
            handle = cell.element_handle()
            page.wait_for_function(f"(cell) => {{ const s = ({_STATE_JS})(cell); return s.text && s.src; }}",
                                   arg=handle, timeout=budget.ms(RUN_ALL_S))
            first = handle.evaluate(_STATE_JS)
            figure = cell.locator(".widget-output img, .jp-OutputArea-output img").first
            (tmp_path / "before.png").write_bytes(figure.screenshot())

            slider = cell.locator(".widget-slider", has_text="threshold2").locator(".noUi-handle").first
            state, latencies = first, []
            for _ in range(MAX_MOVES):
                slider.focus()
                start = time.perf_counter()
                page.keyboard.press("ArrowRight")
                page.wait_for_function(_CHANGED_JS, arg=[handle, state["text"], state["src"]], polling=25,
                                       timeout=budget.ms(REDRAW_S))
                latencies.append(time.perf_counter() - start)
                state = handle.evaluate(_STATE_JS)
                if len(latencies) >= MIN_MOVES and _f1(state["text"]) != _f1(first["text"]):
                    break
            (tmp_path / "after.png").write_bytes(figure.screenshot())
            print(f"\nlesson 07 threshold2 slider: redraw latency per move {', '.join(f'{s:.2f}' for s in latencies)} s "
                  f"(median {statistics.median(latencies):.2f} s); readout before: {first['text'].strip()!r}, "
                  f"after: {state['text'].strip()!r}")
            assert state["src"] != first["src"], f"the figure did not change (screenshots in {tmp_path})"
            assert _f1(state["text"]) != _f1(first["text"]), (
                f"the F1 readout did not change after {len(latencies)} moves of threshold2: {state['text']!r}")
        finally:
            browser.close()
