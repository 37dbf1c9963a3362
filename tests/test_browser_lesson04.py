"""A real browser: JupyterLab in headless Chromium runs lesson 04 and its attention viewer redraws.

Uses the JupyterLab fixture and helpers of tests/test_browser.py (a server over a temporary
copy of `lessons/`, fast mode): opens lesson 04, runs all cells from the Run menu, moves the
viewer's first slider (the density-map row of the selected query) with the keyboard and
asserts that the figure in that cell's output area changed (screenshots before and after); then
that the learner sees no flaw (test_browser._assert_learner_sees_no_flaw: labels in full, no error
or warning printed, no toast). Skips like test_browser.py when Chromium or Playwright is missing, unless
INTERFUSER_REQUIRE_BROWSER=1.
"""
from __future__ import annotations

import pytest
from test_browser import (  # noqa: F401
    SERVER_START_S,
    _assert_learner_sees_no_flaw,
    _browser_page,
    _Budget,
    _click_run_all_cells,
    _move_slider_and_capture,
    _open_lesson,
    _wait_for_run_all_to_finish,
    _widget_cell,
    jupyter_lab,
)

LESSON = "04_fusion_transformer.ipynb"
RUN_ALL_S = 100.0   # [s] all cells of lesson 04 (fast mode) plus the viewer's first render
REDRAW_S = 40.0     # [s] the viewer's redraw after the slider moves
TOTAL_S = 170.0     # [s] the whole test, server start included

POLL_S = 0.25       # [s] between screenshots while waiting for the redraw (sets the latency's resolution)

pytestmark = pytest.mark.browser


def test_lesson04_attention_viewer_redraws_in_jupyterlab(jupyter_lab, tmp_path):
    budget = _Budget(TOTAL_S - SERVER_START_S)
    with _browser_page(budget.ms(RUN_ALL_S)) as page:
        _open_lesson(page, jupyter_lab, LESSON, budget)
        _click_run_all_cells(page)
        # The viewer's controls: a query dropdown, then the row slider (the first slider of the lesson).
        cell, slider, figure = _widget_cell(page, budget, RUN_ALL_S, tmp_path / "no_slider.png")
        assert cell.locator(".widget-dropdown").count() >= 1, "the viewer lost its query dropdown"
        before, after, latency_s = _move_slider_and_capture(page, slider, figure, tmp_path, budget, REDRAW_S,
                                                            poll_s=POLL_S)
        assert latency_s is not None and after != before, (
            f"the attention figure did not change after moving the row slider (screenshots in {tmp_path})")
        print(f"attention viewer: new figure {latency_s:.2f} s after the key presses (polled every {POLL_S} s)")
        _wait_for_run_all_to_finish(page, budget, RUN_ALL_S)
        _assert_learner_sees_no_flaw(page, cell, tmp_path)
