"""docs/CHECKS.md's table of diagnosed mistakes is held to the checks.

Every exercise registered in interfuser_lite.checks.lesson00..11 has at least three rows in its
lesson's section, each row names an exercise of that lesson, and each row's test exists: the file
it names defines the test function (that test feeds the check the wrong answer and asserts its
"Likely mistake" line), so the table cannot list a diagnosis that no test feeds.
"""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TABLE = REPO / "docs" / "CHECKS.md"
LESSON_MODULES = sorted(p.stem for p in (REPO / "interfuser_lite" / "checks").glob("lesson*.py"))
MIN_MISTAKES = 3

_SECTION = re.compile(r"^## Lesson (\d\d)\s*$")
_TEST = re.compile(r"^(tests/[\w/]+\.py)::(test_\w+)$")


def _rows() -> dict[int, list[tuple[str, str, str]]]:
    """{lesson number: [(exercise, mistake, test)]} from the table's sections."""
    rows: dict[int, list[tuple[str, str, str]]] = {}
    lesson = None
    for line in TABLE.read_text().splitlines():
        if (m := _SECTION.match(line)) is not None:
            lesson = int(m.group(1))
            rows.setdefault(lesson, [])
            continue
        if lesson is None or not line.startswith("|"):
            continue
        cells = [c.strip().strip("`").strip() for c in line.strip().strip("|").split("|")]
        if cells[0] in ("exercise", "") or set(cells[0]) <= set("-: "):
            continue          # the header and its rule
        assert len(cells) == 3, f"docs/CHECKS.md, lesson {lesson:02d}: a row needs 3 cells: {line!r}"
        rows[lesson].append((cells[0], cells[1], cells[2]))
    return rows


@pytest.mark.parametrize("module_name", LESSON_MODULES)
def test_every_exercise_lists_its_diagnosed_mistakes(module_name):
    lesson = importlib.import_module(f"interfuser_lite.checks.{module_name}").lesson
    rows = _rows().get(lesson.number)
    assert rows is not None, f"docs/CHECKS.md has no section '## Lesson {lesson.number:02d}'"
    listed = [exercise for exercise, _, _ in rows]
    strangers = sorted(set(listed) - set(lesson.exercises))
    assert not strangers, f"lesson {lesson.number:02d} has no exercise {strangers} (rows of docs/CHECKS.md)"
    for name in lesson.exercises:
        assert listed.count(name) >= MIN_MISTAKES, (
            f"docs/CHECKS.md lists {listed.count(name)} mistakes of {module_name}.{name}; at least "
            f"{MIN_MISTAKES}, each with its test")
    for exercise, mistake, _ in rows:
        assert mistake, f"{module_name}.{exercise}: a row without a mistake"


@pytest.mark.parametrize("module_name", LESSON_MODULES)
def test_every_listed_test_exists(module_name):
    number = int(module_name.removeprefix("lesson"))
    rows = _rows().get(number, [])
    tests = [test for _, _, test in rows]
    repeated = sorted({t for t in tests if tests.count(t) > 1})
    assert not repeated, f"docs/CHECKS.md, lesson {number:02d}: one test per mistake, {repeated} listed twice"
    for test in tests:
        m = _TEST.match(test)
        assert m is not None, f"docs/CHECKS.md, lesson {number:02d}: {test!r} is not tests/FILE.py::test_NAME"
        path, name = REPO / m.group(1), m.group(2)
        assert path.is_file(), f"docs/CHECKS.md names {test}, but {m.group(1)} does not exist"
        assert re.search(rf"^def {name}\(", path.read_text(), re.M), f"{m.group(1)} defines no {name}"


def test_the_table_parses_its_own_layout():
    """A row the parser skips (one above every '## Lesson NN' heading) would hide a mistake from the tests
    above: every table line is a header, a rule or a counted row."""
    counted = sum(len(r) for r in _rows().values())
    lines = [ln.strip() for ln in TABLE.read_text().splitlines() if ln.strip().startswith("|")]
    rows = [ln for ln in lines if not re.match(r"^\|\s*(exercise\s*\||[-: |]+$)", ln)]
    assert counted == len(rows), f"docs/CHECKS.md: {len(rows) - counted} table rows outside a lesson section"
