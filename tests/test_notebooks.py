"""Every course notebook runs top to bottom in a fresh kernel, in fast mode.

solutions/: every check reports correct. lessons/: every check reports not attempted
and the notebook still completes (stubs raise only inside the learner's functions;
demonstrations use the library's reference). The notebooks of the selected tests are
executed once, two kernels at a time (`interfuser_lite.course.execute`).
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from interfuser_lite.course import build, execute

REPO = Path(__file__).resolve().parents[1]
SOLUTIONS = sorted((REPO / "solutions").glob("*.ipynb"))
LESSONS = sorted((REPO / "lessons").glob("*.ipynb"))
pytestmark = pytest.mark.notebooks


@pytest.fixture(scope="session")
def executed(request) -> dict[Path, execute.Executed]:
    """Execute, in parallel, every notebook that a selected test of this module asks for."""
    wanted = []
    for item in request.session.items:
        callspec = getattr(item, "callspec", None)
        if callspec and "notebook" in callspec.params and item.module.__name__ == __name__:
            wanted.append(Path(callspec.params["notebook"]))
    wanted = sorted(set(wanted))
    return execute.execute(wanted, fast=True, workers=2)


def _ids(paths):
    return [f"{p.parent.name}/{p.name}" for p in paths]


def _assert_ran(done: execute.Executed) -> list[tuple[str, str]]:
    assert done.error is None, f"{done.path.name} failed:\n{done.error}"
    # No time assertion here (a shared machine makes it flaky): benchmarks/course_notebooks.py measures it.
    results = execute.check_results(done.nb)
    source = json.loads(done.path.read_text())
    assert len(results) == execute.check_calls(source), (
        f"{done.path.name}: {execute.check_calls(source)} check calls but {len(results)} check results shown "
        f"(a check call must be the last line of its cell): {results}")
    return results


@pytest.mark.parametrize("notebook", SOLUTIONS, ids=_ids(SOLUTIONS))
def test_solution_notebook_runs_and_every_check_is_correct(notebook, executed):
    results = _assert_ran(executed[notebook])
    wrong = [(n, o) for n, o in results if o != "correct"]
    assert not wrong, f"{notebook.name}: checks not correct in the solutions: {wrong}"


@pytest.mark.parametrize("notebook", LESSONS, ids=_ids(LESSONS))
def test_lesson_notebook_runs_and_every_check_is_not_attempted(notebook, executed):
    results = _assert_ran(executed[notebook])
    other = [(n, o) for n, o in results if o != "not_attempted"]
    assert not other, f"{notebook.name}: a fresh lesson should report every check not attempted: {other}"


def test_every_solution_has_a_lesson_and_the_lessons_are_in_sync():
    assert [p.name for p in SOLUTIONS] == [p.name for p in LESSONS]
    assert not build.stale(), "run `python -m interfuser_lite course build`"


def test_marker_parsing_counts_displayed_results():
    # The harness itself: a displayed result, a printed one, and a check call count.
    nb = {"cells": [
        {"cell_type": "code", "source": "check.a(f)", "outputs": [
            {"output_type": "execute_result", "data": {"text/plain": "[check] a: correct\nGood."}}]},
        {"cell_type": "code", "source": ["x = 1\n", "check.b(g)"], "outputs": [
            {"output_type": "stream", "name": "stdout", "text": ["[check] b: not_attempted\n"]}]},
        {"cell_type": "markdown", "source": "check.c(h) in prose is not a call"},
    ]}
    assert execute.check_results(nb) == [("a", "correct"), ("b", "not_attempted")]
    assert execute.check_calls(nb) == 2
