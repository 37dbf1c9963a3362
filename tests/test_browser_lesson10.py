"""A real browser: lesson 10's scrubber replays the safety mind map, in seconds of the drive.

JupyterLab over a temporary copy of `lessons/` (the fixture of tests/test_browser.py), headless
Chromium through Playwright: run all cells of lesson 10 from the Run menu (two short drives in fast
mode, each with its progress bar), then move the "drive time t [s]" scrubber three steps with the
keyboard and assert that the mind map changed and that the scrubber's readout moved by three steps
of 0.5 s (the kept records' spacing, which the mind map's title prints as t). Then the learner sees
no flaw (test_browser._assert_learner_sees_no_flaw: labels in full, no error or warning printed by
any cell, no toast). Skips like test_browser.py when Chromium or Playwright is missing, unless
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

LESSON = "10_closed_loop.ipynb"
RUN_ALL_S = 240.0   # [s] lesson 10 (fast mode: the model, two short drives) up to the scrubber's first mind map
REDRAW_S = 40.0     # [s] the mind map's redraw after the scrubber moves
TOTAL_S = 400.0     # [s] the whole test, server start included
PRESSES = 3         # ArrowRight presses on the scrubber
STEP_S = 0.5        # [s] the scrubber's step: a kept record every 10 steps of 20 Hz

pytestmark = pytest.mark.browser


def _readout_s(slider) -> float:
    """The scrubber's readout [s] (ipywidgets shows the value beside the slider)."""
    return float(slider.locator(".widget-readout").first.text_content().strip())


def test_lesson10_scrubber_changes_the_mind_map_in_seconds(jupyter_lab, tmp_path):
    budget = _Budget(TOTAL_S - SERVER_START_S)
    with _browser_page(budget.ms(RUN_ALL_S)) as page:
        _open_lesson(page, jupyter_lab, LESSON, budget)
        _click_run_all_cells(page)
        cell, handle, figure = _widget_cell(page, budget, RUN_ALL_S, tmp_path / "no_scrubber.png",
                                            slider_text="drive time t [s]")
        scrubber = cell.locator(".widget-slider", has_text="drive time t [s]").first
        t_before = _readout_s(scrubber)
        before, after, latency_s = _move_slider_and_capture(page, handle, figure, tmp_path, budget, REDRAW_S,
                                                            presses=PRESSES)
        t_after = _readout_s(scrubber)
        print(f"\nlesson 10 scrubber: {t_before:.1f} s -> {t_after:.1f} s, new mind map after "
              f"{latency_s if latency_s is None else round(latency_s, 2)} s")
        assert latency_s is not None and after != before, (
            f"the mind map did not change when the scrubber moved (screenshots in {tmp_path})")
        assert t_after == pytest.approx(t_before + PRESSES * STEP_S), (
            f"the scrubber moved from {t_before} to {t_after} after {PRESSES} steps: not {STEP_S} s per step")
        _wait_for_run_all_to_finish(page, budget, RUN_ALL_S)
        _assert_learner_sees_no_flaw(page, cell, tmp_path)
