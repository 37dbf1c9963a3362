"""The learner's help path works the way a learner takes it (interfuser_lite.checks._core).

For every lesson in lessons/ (the learner's copy): the import line(s) of the lesson's own
first cell are executed in a fresh namespace, then every hint of every exercise and its
solution are called there, and every commented "Stuck?" line of the lesson is uncommented
and run. A lesson whose import cell loses `hint` or `solution` fails here. No kernel: plain
exec, so the whole module runs in seconds.
"""
from __future__ import annotations

import contextlib
import importlib
import io
import json
import re
from pathlib import Path

import pytest

from interfuser_lite.checks._core import Lesson
from interfuser_lite.course import build

REPO = Path(__file__).resolve().parents[1]
LESSONS = sorted((REPO / "lessons").glob("*.ipynb"))
CHECKS_IMPORT = re.compile(r"^from interfuser_lite\.checks\.lesson\d\d import .*$", re.MULTILINE)
HELP_LINE = re.compile(r"^[ \t]*#[ \t]*(?P<call>(?P<kind>hint|solution)\.(?P<name>\w+)\(.*\))[ \t]*$", re.MULTILINE)


def _code_cells(nb: dict) -> list[str]:
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def _run(code: str, namespace: dict) -> str:
    """Execute code as a cell would, returning what it printed."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(code, namespace)  # noqa: S102 - running the notebook's own lines is the point of this test
    return out.getvalue()


def _lesson_namespace(nb: dict, where: str) -> dict:
    """A fresh namespace holding what the lesson's own checks import line(s) define."""
    lines = [m.group(0) for src in _code_cells(nb) for m in CHECKS_IMPORT.finditer(src)]
    assert lines, f"{where}: no cell imports from interfuser_lite.checks.lessonNN"
    namespace: dict = {}
    for line in lines:
        _run(line, namespace)
    return namespace


def _solution_region(lesson: int, task: int) -> list[str]:
    """The non-blank lines between the markers of task `task` in solutions/NN_*.ipynb."""
    (path,) = sorted((REPO / "solutions").glob(f"{lesson:02d}_*.ipynb"))
    nb = build.read_notebook(path)
    tasks = build.find_tasks(nb, lesson, str(path))
    (cell,) = [t.cell_index for t in tasks if t.number == task]
    regions: list[list[str]] = []       # a cell may hold several regions, numbered in order
    inside = False
    for line in "".join(nb["cells"][cell]["source"]).splitlines():
        if build.BEGIN.match(line):
            regions.append([])
            inside = True
        elif build.END.match(line):
            inside = False
        elif inside and line.strip():
            regions[-1].append(line)
    return regions[[t.number for t in tasks if t.cell_index == cell].index(task)]


def run_help_path(notebook: Path) -> dict[str, int]:
    """Take the lesson's help path as a learner does; returns exercise -> "Stuck?" lines run.

    Raises (NameError, AssertionError) where a learner would meet an error or an empty answer.
    """
    nb = json.loads(notebook.read_text(encoding="utf-8"))
    number = build.lesson_number(notebook)
    lesson: Lesson = importlib.import_module(f"interfuser_lite.checks.lesson{number:02d}").lesson
    namespace = _lesson_namespace(nb, notebook.name)
    for name, ex in lesson.exercises.items():
        for k in range(1, len(ex.hints) + 1):
            shown = _run(f"hint.{name}({k})", namespace)
            assert shown.startswith(f"Hint {k} of {len(ex.hints)} for {name}") and ex.hints[k - 1] in shown, (
                f"{notebook.name}: hint.{name}({k}) printed {shown!r}")
        shown = _run(f"solution.{name}()", namespace)
        missing = [ln for ln in _solution_region(number, ex.task) if ln not in shown]
        assert not missing, f"{notebook.name}: solution.{name}() lacks the reference line {missing[0]!r}"
        assert "### BEGIN SOLUTION" not in shown and "NotImplementedError" not in shown
    ran: dict[str, set[str]] = {}
    for src in _code_cells(nb):
        for m in HELP_LINE.finditer(src):
            shown = _run(m["call"], namespace)      # the line, uncommented, in the lesson's namespace
            assert shown.strip(), f"{notebook.name}: `{m['call']}` printed nothing"
            assert m["name"] in lesson.exercises, f"{notebook.name}: `{m['call']}` names no exercise of the lesson"
            ran.setdefault(m["name"], set()).add(m["kind"])
    for name in lesson.exercises:
        assert ran.get(name) == {"hint", "solution"}, (
            f"{notebook.name}: exercise {name} needs a commented `# hint.{name}(1)` and `# solution.{name}()` "
            f"line (its \"Stuck?\" lines); found {sorted(ran.get(name, ()))}")
    return {name: len(kinds) for name, kinds in ran.items()}


@pytest.mark.parametrize("notebook", LESSONS, ids=[p.name for p in LESSONS])
def test_every_hint_solution_and_stuck_line_works_from_the_lessons_own_imports(notebook):
    assert run_help_path(notebook)


def test_every_check_module_has_its_lesson_here():
    modules = sorted(int(p.stem[-2:]) for p in (REPO / "interfuser_lite" / "checks").glob("lesson[0-9][0-9].py"))
    assert [build.lesson_number(p) for p in LESSONS] == modules


@pytest.mark.parametrize("lost", ["hint", "solution"])
def test_a_lesson_whose_import_cell_loses_a_name_fails(tmp_path, lost):
    src = REPO / "lessons" / "07_decoding.ipynb"
    text = src.read_text(encoding="utf-8")
    assert "import check, hint, solution" in text
    broken = tmp_path / src.name
    broken.write_text(text.replace("import check, hint, solution", "import check, " +
                                   ("solution" if lost == "hint" else "hint")), encoding="utf-8")
    with pytest.raises(NameError, match=lost):
        run_help_path(broken)


@pytest.mark.parametrize("asked, shown", [(9, "9"), (0, "0"), (-1, "-1"), (1.5, "1.5"), ("2", "'2'"),
                                          (None, "None"), (True, "True")])
def test_a_hint_number_out_of_range_prints_one_line_and_no_traceback(asked, shown):
    from interfuser_lite.checks.lesson07 import hint

    out = _run("hint.local_maxima(asked)", {"hint": hint, "asked": asked})
    assert out == f"local_maxima has hints 1 to 3; you asked for hint {shown}: try hint.local_maxima(1)\n"


def test_the_last_hint_points_to_the_solution():
    from interfuser_lite.checks.lesson07 import hint

    last = len(importlib.import_module("interfuser_lite.checks.lesson07").lesson.exercises["local_maxima"].hints)
    out = _run(f"hint.local_maxima({last})", {"hint": hint})
    assert out.startswith(f"Hint {last} of {last} for local_maxima (the last one; solution.local_maxima()")
    assert out.count("\n") == 1
