"""A real browser: lesson 07's threshold2 slider redraws the decoded boxes and the F1 readout.

JupyterLab over a temporary copy of `lessons/` (the fixture of tests/test_browser.py), headless
Chromium through Playwright: run all cells of lesson 07 from the Run menu, move the
threshold2 slider with the keyboard, and assert that the figure AND the F1 readout over the
sample's frames change. The widget only decodes stored maps and draws (the model ran once,
earlier in the notebook), so the redraw should come back within about a second: the test
measures the latency of each move, from the key press to the new readout and figure in the
page, and prints it. Its assertion is looser than that (REDRAW_S), as a loaded CI machine
must not fail it; the printed figure is the measurement. Then threshold1 goes to 1.00, and the
readout must say that this switches criterion 1 off; and the learner sees no flaw
(test_browser._assert_learner_sees_no_flaw: labels in full, no error or warning printed, no toast).
"""
from __future__ import annotations

import re
import statistics
import time

import pytest
from test_browser import (  # noqa: F401
    SERVER_START_S,
    _assert_learner_sees_no_flaw,
    _browser_page,
    _Budget,
    _click_run_all_cells,
    _open_lesson,
    _screenshot,
    _wait_for_run_all_to_finish,
    jupyter_lab,
)

LESSON = "07_decoding.ipynb"
RUN_ALL_S = 120.0      # [s] all cells of lesson 07 (the model over 100 frames) plus the first widget render
REDRAW_S = 15.0        # [s] the most one slider move may take on a loaded machine (expected: about 1 s)
MIN_MOVES = 3          # slider steps of 0.05 timed (the median is the reported latency)
MAX_MOVES = 6          # steps tried until the F1 value itself has changed
TOTAL_S = 240.0        # [s] the whole test, server start included

pytestmark = pytest.mark.browser

# The page is queried afresh at every poll (JupyterLab may re-render a cell, so an element handle can go stale).
_CELL_JS = """(() => [...document.querySelectorAll('.jp-CodeCell')].find(c =>
    [...c.querySelectorAll('.widget-slider')].some(s => s.textContent.includes('threshold2'))))()"""
# The widget cell's state: the readout line (an HTML widget), the figure's source (an Image widget's blob URL, new at
# every redraw), the threshold2 slider's own readout.
_STATE_JS = f"""() => {{
    const cell = {_CELL_JS};
    if (!cell) return null;
    const out = cell.querySelector('.jp-Cell-outputWrapper') || cell;
    const pre = [...out.querySelectorAll('pre')].map(p => p.textContent).find(t => t.includes('F1'));
    const img = out.querySelector('img');
    const slider = [...cell.querySelectorAll('.widget-slider')].find(s => s.textContent.includes('threshold2'));
    const readout = slider && slider.querySelector('.widget-readout');
    return {{text: pre || null, src: img ? img.getAttribute('src') : null,
             readout: readout ? (readout.textContent || readout.value || '') : null}};
}}"""
_DUMP_JS = f"""() => {{ const cell = {_CELL_JS}; if (!cell) return 'no widget cell';
    const out = cell.querySelector('.jp-Cell-outputWrapper') || cell;
    return out.innerHTML.replace(/src="(data|blob):[^"]{{40}}[^"]*"/g, m => `src=[${{m.length}} chars]`); }}"""
_NOTE_JS = f"(note) => {{ const s = ({_STATE_JS})(); return !!(s && s.text && s.text.includes(note)); }}"
_READY_JS = f"() => {{ const s = ({_STATE_JS})(); return !!(s && s.text && s.src); }}"
_MOVED_JS = f"(before) => {{ const s = ({_STATE_JS})(); return !!(s && s.readout !== before); }}"
_REDRAWN_JS = f"""([text, src]) => {{ const s = ({_STATE_JS})();
    return !!(s && s.text && s.src && s.text !== text && s.src !== src); }}"""


def _f1(text: str) -> str:
    match = re.search(r"F1 (\d+\.\d+)", text)
    assert match, f"no F1 value in the readout {text!r}"
    return match.group(1)


def _move_threshold2(page, slider, before: dict, budget: _Budget) -> float:
    """Press ArrowRight on the threshold2 slider until its readout moves (a press can land before the
    handle has focus); then wait for the new readout line and figure. Returns the seconds from the press
    that moved the slider to the redraw in the page."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    for _ in range(3):
        slider.focus()
        start = time.perf_counter()
        page.keyboard.press("ArrowRight")
        try:
            page.wait_for_function(_MOVED_JS, arg=before["readout"], polling=25, timeout=budget.ms(3.0))
            break
        except PlaywrightTimeout:
            continue
    else:
        pytest.fail(f"the threshold2 slider did not move on ArrowRight (readout {before['readout']!r})")
    page.wait_for_function(_REDRAWN_JS, arg=[before["text"], before["src"]], polling=25, timeout=budget.ms(REDRAW_S))
    return time.perf_counter() - start


def _run_all_cells(page, budget: _Budget, tries: int = 3) -> None:
    """Run > Run All Cells, as a learner would; again if no cell has started within 20 s (on a loaded
    machine the first click can land before the notebook accepts commands)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    started = ("() => [...document.querySelectorAll('.jp-InputPrompt')]"
               ".some(p => /\\[(\\*|\\d+)\\]/.test(p.textContent))")
    for _ in range(tries):
        _click_run_all_cells(page)
        try:
            page.wait_for_function(started, polling=250, timeout=budget.ms(20.0))
            return
        except PlaywrightTimeout:
            page.keyboard.press("Escape")
    pytest.fail(f"Run All Cells started no cell after {tries} tries")


def test_lesson07_threshold2_slider_changes_figure_and_f1(jupyter_lab, tmp_path):
    budget = _Budget(TOTAL_S - SERVER_START_S)
    with _browser_page(budget.ms(RUN_ALL_S)) as page:
        try:
            _open_lesson(page, jupyter_lab, LESSON, budget)
            _run_all_cells(page, budget)

            # The widget's first render (readout and figure), then the end of Run All.
            page.wait_for_function(_READY_JS, polling=100, timeout=budget.ms(RUN_ALL_S))
            page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=budget.ms(RUN_ALL_S))
            cell = page.locator(".jp-CodeCell", has=page.locator(".widget-slider", has_text="threshold2")).first
            cell.scroll_into_view_if_needed()
            time.sleep(1.0)
            first = page.evaluate(_STATE_JS)
            figure = cell.locator(".jp-Cell-outputWrapper img").first
            shot = _screenshot(figure, 10.0)
            if shot:
                (tmp_path / "before.png").write_bytes(shot)

            slider = cell.locator(".widget-slider", has_text="threshold2").locator(".noUi-handle").first
            state, latencies = first, []
            for _ in range(MAX_MOVES):
                latencies.append(_move_threshold2(page, slider, state, budget))
                state = page.evaluate(_STATE_JS)
                if len(latencies) >= MIN_MOVES and _f1(state["text"]) != _f1(first["text"]):
                    break
            shot = _screenshot(figure, 10.0)
            if shot:
                (tmp_path / "after.png").write_bytes(shot)
            per_move = ", ".join(f"{s:.2f}" for s in latencies)
            print(f"\nlesson 07 threshold2 slider: redraw latency per move {per_move} s "
                  f"(median {statistics.median(latencies):.2f} s); readout before: {first['text'].strip()!r}, "
                  f"after: {state['text'].strip()!r}")
            assert state["src"] != first["src"], f"the figure did not change (screenshots in {tmp_path})"
            assert _f1(state["text"]) != _f1(first["text"]), (
                f"the F1 readout did not change after {len(latencies)} moves of threshold2: {state['text']!r}")
            # threshold1 at its end, 1.00, switches criterion 1 off (no probability exceeds 1): the readout says so.
            cell.locator(".widget-slider", has_text="threshold1").locator(".noUi-handle").first.focus()
            for _ in range(3):
                page.keyboard.press("ArrowRight")
            page.wait_for_function(_NOTE_JS, arg="switches criterion 1 off", polling=100, timeout=budget.ms(REDRAW_S))
            _wait_for_run_all_to_finish(page, budget, RUN_ALL_S)
            _assert_learner_sees_no_flaw(page, cell, tmp_path)
        except Exception:
            page.screenshot(path=str(tmp_path / "failure.png"))
            (tmp_path / "failure_cell.txt").write_text(str(page.evaluate(_DUMP_JS)))
            raise
