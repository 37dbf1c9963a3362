"""A real browser: lesson 09's safety-factor slider changes the LP's answer and the speed profile.

JupyterLab over a temporary copy of `lessons/` (the fixture of tests/test_browser.py), headless
Chromium through Playwright: run all cells of lesson 09 from the Run menu, move the "safety
factor" slider with the keyboard, and assert that the figure (feasible region and speed profile)
AND the printed LP readout change. The callback re-drives a short scripted scene (about 0.3 s of
CPU), so a move should come back within about a second: the test measures the latency of each
move, from the key press to the new readout and figure in the page, and prints it. Its assertion
is looser (REDRAW_S), as a loaded CI machine must not fail it; the printed figure is the measurement.
Then the learner sees no flaw (test_browser._assert_learner_sees_no_flaw: the sliders' labels in full,
no error or warning printed by any cell, no toast over the LP's printed answer).
"""
from __future__ import annotations

import statistics
import time

import pytest
from test_browser import (  # noqa: F401
    SERVER_START_S,
    _assert_learner_sees_no_flaw,
    _browser_page,
    _Budget,
    _click_run_all_cells,
    _keep_screenshot,
    _open_lesson,
    _wait_for_run_all_to_finish,
    _widget_cell,
    jupyter_lab,
)

LESSON = "09_safety_controller.ipynb"
RUN_ALL_S = 120.0      # [s] all cells of lesson 09 (fast mode) plus the first widget render
REDRAW_S = 15.0        # [s] the most one slider move may take on a loaded machine (expected: under 1 s)
MOVES = 3              # slider steps of 0.1 timed (the median is the reported latency)
TOTAL_S = 240.0        # [s] the whole test, server start included

pytestmark = pytest.mark.browser

# In the widget cell: the LP readout printed by the callback and the figure it drew.
_STATE_JS = """(cell) => {
    const pre = [...cell.querySelectorAll('.widget-output pre, .jp-OutputArea-output pre')]
        .map(p => p.textContent).find(t => t.includes('LP at'));
    const img = cell.querySelector('.widget-output img') || cell.querySelector('.jp-OutputArea-output img');
    return {text: pre || null, src: img ? img.getAttribute('src') : null};
}"""
_CHANGED_JS = """([cell, src]) => {
    const img = cell.querySelector('.widget-output img') || cell.querySelector('.jp-OutputArea-output img');
    const pre = [...cell.querySelectorAll('.widget-output pre, .jp-OutputArea-output pre')]
        .map(p => p.textContent).find(t => t.includes('LP at'));
    return pre && img && img.getAttribute('src') && img.getAttribute('src') !== src;
}"""


def test_lesson09_safety_factor_slider_changes_the_lp_and_the_speed_profile(jupyter_lab, tmp_path):
    budget = _Budget(TOTAL_S - SERVER_START_S)
    with _browser_page(budget.ms(RUN_ALL_S)) as page:
        _open_lesson(page, jupyter_lab, LESSON, budget)
        _click_run_all_cells(page)
        # The widget cell: the one whose sliders include the safety factor.
        cell, slider, figure = _widget_cell(page, budget, RUN_ALL_S, tmp_path / "no_widget.png",
                                            slider_text="safety factor",
                                            figure_css=".widget-output img, .jp-OutputArea-output img")
        handle = cell.element_handle()
        page.wait_for_function(f"(cell) => {{ const s = ({_STATE_JS})(cell); return s.text && s.src; }}",
                               arg=handle, timeout=budget.ms(RUN_ALL_S))
        first = handle.evaluate(_STATE_JS)
        _keep_screenshot(figure, tmp_path / "before.png")

        state, latencies = first, []
        for _ in range(MOVES):
            slider.focus()
            start = time.perf_counter()
            page.keyboard.press("ArrowRight")
            page.wait_for_function(_CHANGED_JS, arg=[handle, state["src"]], polling=25, timeout=budget.ms(REDRAW_S))
            latencies.append(time.perf_counter() - start)
            time.sleep(0.2)   # the readout and the image of one redraw land together; let both settle
            state = handle.evaluate(_STATE_JS)
        _keep_screenshot(figure, tmp_path / "after.png")
        print(f"\nlesson 09 safety-factor slider: redraw latency per move "
              f"{', '.join(f'{s:.2f}' for s in latencies)} s (median {statistics.median(latencies):.2f} s); "
              f"readout before: {first['text'].strip()!r}, after: {state['text'].strip()!r}")
        assert state["src"] != first["src"], f"the figure did not change (screenshots in {tmp_path})"
        assert state["text"] != first["text"], (
            f"the LP readout did not change after {MOVES} moves of the safety factor: {state['text']!r}")
        _wait_for_run_all_to_finish(page, budget, RUN_ALL_S)
        _assert_learner_sees_no_flaw(page, cell, tmp_path)
