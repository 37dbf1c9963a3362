"""A real browser: JupyterLab in headless Chromium runs lesson 04 and its attention viewer redraws.

Uses the JupyterLab fixture and helpers of tests/test_browser.py (a server over a temporary
copy of `lessons/`, fast mode): opens lesson 04, runs all cells from the Run menu, moves the
viewer's first slider (the density-map row of the selected query) with the keyboard and
asserts that the figure in that cell's output area changed (screenshots before and after).
Skips like test_browser.py when Chromium or Playwright is missing, unless
INTERFUSER_REQUIRE_BROWSER=1.
"""
from __future__ import annotations

import time

import pytest
from test_browser import CHROMIUM, CHROMIUM_ARGS, SERVER_START_S, _Budget, _screenshot, jupyter_lab  # noqa: F401

LESSON = "04_fusion_transformer.ipynb"
RUN_ALL_S = 100.0   # [s] all cells of lesson 04 (fast mode) plus the viewer's first render
REDRAW_S = 40.0     # [s] the viewer's redraw after the slider moves
TOTAL_S = 170.0     # [s] the whole test, server start included

POLL_S = 0.25       # [s] between screenshots while waiting for the redraw (sets the latency's resolution)

pytestmark = pytest.mark.browser


def _wait_for_new_figure(locator, before: bytes, timeout_s: float) -> tuple[bytes, float | None]:
    """Poll screenshots until the figure differs from `before`: (settled screenshot, seconds until the
    first different one), or (before, None) when it did not change within timeout_s."""
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        time.sleep(POLL_S)
        now = _screenshot(locator, 10.0)
        if now is not None and now != before:
            latency = time.monotonic() - start
            time.sleep(1.0)  # let the redraw settle, then keep the final picture
            return _screenshot(locator, 10.0) or now, latency
    return before, None


def test_lesson04_attention_viewer_redraws_in_jupyterlab(jupyter_lab, tmp_path):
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

            # The viewer's controls: a query dropdown, then the row slider (the first slider of the lesson).
            slider = page.locator(".widget-slider .noUi-handle").first
            try:
                slider.wait_for(state="attached", timeout=budget.ms(RUN_ALL_S))
            except Exception:
                page.screenshot(path=str(tmp_path / "no_slider.png"))
                raise
            cell = page.locator(".jp-CodeCell", has=page.locator(".widget-slider")).first
            assert cell.locator(".widget-dropdown").count() >= 1, "the viewer lost its query dropdown"
            cell.scroll_into_view_if_needed()
            figure = cell.locator(".jp-OutputArea-output img").first
            figure.wait_for(state="visible", timeout=budget.ms(RUN_ALL_S))
            time.sleep(1.0)
            before = figure.screenshot()  # the figure only: the slider's own label changes too
            (tmp_path / "before.png").write_bytes(before)

            slider.focus()
            for _ in range(3):
                page.keyboard.press("ArrowRight")
            after, latency_s = _wait_for_new_figure(figure, before, budget.ms(REDRAW_S) / 1000.0)
            (tmp_path / "after.png").write_bytes(after)
            assert latency_s is not None and after != before, (
                f"the attention figure did not change after moving the row slider (screenshots in {tmp_path})")
            print(f"attention viewer: new figure {latency_s:.2f} s after the key presses (polled every {POLL_S} s)")
        finally:
            browser.close()
