"""The exercise checks are tested like code (interfuser_lite.checks).

Every check: passes the reference, reports not attempted on the stub, and fails each
enumerated plausible wrong answer with its intended outcome and message. The cases are the
CASES of tests/test_checks_lessonNN.py, run here by the same tests; the tests of those files
feed each check the mistakes it diagnoses, one test per mistake (docs/CHECKS.md lists them).
"""
from __future__ import annotations

import importlib
import json
import time
from pathlib import Path

import numpy as np
import pytest

from interfuser_lite.checks import _core
from interfuser_lite.checks._core import CheckResult, Diagnosis, Lesson, call, expect_array
from interfuser_lite.course import build

REPO = Path(__file__).resolve().parents[1]


def _stub(*args, **kwargs):
    raise NotImplementedError("Lesson 99, task 1: a stub")


# ---------------------------------------------------------------- the framework
def _toy_lesson() -> Lesson:
    toy = Lesson(99)

    @toy.exercise("double", task=1, hints=["multiply by two", "x * 2"], success="Doubling buys nothing.")
    def _(fn):
        x = np.arange(6.0).reshape(2, 3)
        expect_array(call(fn, x, time_limit_s=1.0), 2 * x, "double(x)", atol=1e-9, axes=("row", "column"),
                     diagnoses=[Diagnosis("you tripled it", variant=3 * x)])
    return toy


def test_outcomes_of_the_framework():
    check = _toy_lesson().check
    assert check.double(lambda x: 2 * x).outcome == "correct"
    assert check.double(_stub).outcome == "not_attempted"
    assert "Lesson 99, task 1" in check.double(_stub).message
    assert check.double(lambda x: None).outcome == "wrong_type"
    assert "forget a `return`" in check.double(lambda x: None).message
    assert check.double(lambda x: (2 * x).tolist()).outcome == "wrong_type"
    r = check.double(lambda x: 2 * x.T)
    assert r.outcome == "wrong_shape" and "(2, 3)" in r.message and "(3, 2)" in r.message
    assert check.double(lambda x: (2 * x).astype(str)).outcome == "wrong_dtype"
    r = check.double(lambda x: 3 * x)
    assert r.outcome == "wrong_values" and "you tripled it" in r.message
    r = check.double(lambda x: 2 * x + (x == 5))
    assert r.outcome == "wrong_values" and "1 of 6" in r.message and "row 1, column 2" in r.message
    assert "10" not in r.message.replace("1 of 6", "")  # the expected value (10) is never shown
    r = check.double(42)
    assert r.outcome == "wrong_type" and "no parentheses" in r.message


def test_crash_shows_only_the_learners_frames():
    def learner(x):
        return helper(x)

    def helper(x):
        return x[10, 10]

    r = _toy_lesson().check.double(learner)
    assert r.outcome == "crashed"
    assert "IndexError" in r.message and "helper" in r.message and "learner" in r.message
    assert "_core.py" not in r.message and "threading" not in r.message


def test_timeout_is_reported_and_does_not_hang():
    start = time.perf_counter()
    r = _toy_lesson().check.double(lambda x: time.sleep(3) or 2 * x)
    assert r.outcome == "timeout" and time.perf_counter() - start < 2.5


def test_learner_cannot_corrupt_the_case_by_writing_into_it():
    def inplace(x):
        x *= 2
        return x
    assert _toy_lesson().check.double(inplace).outcome == "correct"


def test_result_display_carries_the_marker():
    r = CheckResult("bev_histogram", "correct", "Well done.")
    assert str(r).splitlines()[0] == "[check] bev_histogram: correct"
    assert repr(r) == str(r)
    assert "[check] bev_histogram: correct" in r._repr_html_() and "#2e7d32" in r._repr_html_()
    assert "Correct" in r._repr_markdown_()
    bad = CheckResult("x", "crashed", "<b>not html</b>")
    assert "<b>not html</b>" not in bad._repr_html_() and "&lt;b&gt;" in bad._repr_html_()
    with pytest.raises(ValueError, match="outcome"):
        CheckResult("x", "maybe", "")


def test_hints_are_numbered_and_bounded(capsys):
    hint = _toy_lesson().hint
    hint.double()
    assert "Hint 1 of 2 for double: multiply by two" in capsys.readouterr().out
    hint.double(2)
    assert "Hint 2 of 2" in capsys.readouterr().out
    hint.double(3)   # out of range: one line, no traceback (tests/test_help.py: 0, negatives, non-integers)
    assert capsys.readouterr().out == "double has hints 1 to 2; you asked for hint 3: try hint.double(1)\n"
    with pytest.raises(AttributeError, match="its exercises are: double"):
        hint.triple()


# ---------------------------------------------------------------- every lesson's checks
LESSON_MODULES = sorted(p.stem for p in (REPO / "interfuser_lite" / "checks").glob("lesson*.py"))


@pytest.mark.parametrize("module_name", LESSON_MODULES)
def test_every_exercise_matches_a_task_of_its_solution_notebook(module_name, capsys):
    module = importlib.import_module(f"interfuser_lite.checks.{module_name}")
    lesson = module.lesson
    paths = sorted((REPO / "solutions").glob(f"{lesson.number:02d}_*.ipynb"))
    assert len(paths) == 1, f"one solutions notebook for lesson {lesson.number:02d}"
    nb = json.loads(paths[0].read_text())
    tasks = {t.number: t for t in build.find_tasks(nb, lesson.number)}
    for ex in lesson.exercises.values():
        assert ex.task in tasks, f"{ex.name}: task {ex.task} has no solution region"
        # The solution region's cell defines the function the check is named after.
        module.solution.__getattr__(ex.name)()
        shown = capsys.readouterr().out
        assert f"def {ex.name}(" in shown and "### BEGIN SOLUTION" not in shown
        assert len(ex.hints) >= 2


def _every_case() -> dict:
    """The cases of the per-lesson files (tests/test_checks_lessonNN.py): {module: {exercise:
    (reference, [(wrong answer, outcome, phrase)])}}. The generic tests below run every one of them."""
    import sys

    sys.path.insert(0, str(REPO / "tests"))
    cases = {}
    for path in sorted((REPO / "tests").glob("test_checks_lesson*.py")):
        found = getattr(importlib.import_module(path.stem), "CASES", {})
        if found and all(k.startswith("lesson") for k in found):   # {module: {exercise: ...}}
            cases.update(found)
        elif found:                                                 # {exercise: ...} of the file's lesson
            cases[path.stem.removeprefix("test_checks_")] = found
    return cases


# Every lesson's cases, of the check modules that exist.
EVERY_CASE = {m: ex for m, ex in _every_case().items() if m in LESSON_MODULES}


def _all_cases():
    for module_name, exercises in EVERY_CASE.items():
        for name, (_, wrongs) in exercises.items():
            for i, (fn, outcome, phrase) in enumerate(wrongs):
                yield pytest.param(module_name, name, fn, outcome, phrase, id=f"{module_name}.{name}.wrong{i}")


def _lesson_stub(module_name: str):
    def _stub(*args, **kwargs):
        raise NotImplementedError(f"Lesson {module_name.removeprefix('lesson')}, task 1: a stub")
    return _stub


@pytest.fixture()
def _one_torch_thread():
    """The checks of the torch lessons run their cases on one thread (restored afterwards)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_every_lesson_check_module_has_cases():
    """Every exercise has its reference here; its wrong answers are CASES' plus the diagnosis tests
    (at least three mistakes per exercise, each with its test: tests/test_checks_mistakes_table.py)."""
    every = _every_case()
    assert set(every) == set(LESSON_MODULES), f"check modules without cases: {set(LESSON_MODULES) - set(every)}"
    for module_name, exercises in every.items():
        module = importlib.import_module(f"interfuser_lite.checks.{module_name}")
        assert set(exercises) == set(module.lesson.exercises), module_name


@pytest.mark.usefixtures("_one_torch_thread")
@pytest.mark.parametrize("module_name,name", [(m, n) for m, ex in EVERY_CASE.items() for n in ex])
def test_check_passes_the_reference_and_reports_the_stub(module_name, name):
    module = importlib.import_module(f"interfuser_lite.checks.{module_name}")
    reference = EVERY_CASE[module_name][name][0]
    result = getattr(module.check, name)(reference)
    assert result.outcome == "correct", str(result)
    stub = getattr(module.check, name)(_lesson_stub(module_name))
    assert stub.outcome == "not_attempted", str(stub)


@pytest.mark.usefixtures("_one_torch_thread")
@pytest.mark.parametrize("module_name,name,fn,outcome,phrase", list(_all_cases()))
def test_check_fails_a_plausible_wrong_answer(module_name, name, fn, outcome, phrase):
    module = importlib.import_module(f"interfuser_lite.checks.{module_name}")
    result = getattr(module.check, name)(fn)
    assert result.outcome == outcome, str(result)
    assert phrase in result.message, str(result)


def test_call_reports_learner_errors_as_outcomes():
    with pytest.raises(_core.CheckFailure) as info:
        call(_stub)
    assert info.value.outcome == "not_attempted"
    with pytest.raises(_core.CheckFailure) as info:
        call(lambda: 1 / 0)
    assert info.value.outcome == "crashed" and "ZeroDivisionError" in info.value.message


def test_crash_diagnoses_name_the_mistake_only_on_a_matching_crash():
    rules = (("ZeroDivisionError", "you divided by the empty count"), ("ZeroDivision", "never reached"))
    with pytest.raises(_core.CheckFailure) as info, _core.crash_diagnoses(*rules):
        call(lambda: 1 / 0)
    assert info.value.outcome == "crashed"
    assert info.value.message.endswith("\nLikely mistake: you divided by the empty count")   # the first rule wins
    with pytest.raises(_core.CheckFailure) as info, _core.crash_diagnoses(*rules):
        call(lambda: [][1])
    assert "Likely mistake" not in info.value.message                  # another crash: nothing named
    with pytest.raises(_core.CheckFailure) as info, _core.crash_diagnoses(("Lesson", "a stub is no crash")):
        call(_stub)
    assert info.value.outcome == "not_attempted" and "Likely mistake" not in info.value.message


def test_type_names_read_as_english():
    check = _toy_lesson().check
    r = check.double(lambda x: 3)
    assert "should be a numpy array, got an integer" in r.message, r.message
    assert "a ndarray" not in r.message and "a int" not in r.message


def test_a_correct_projection_with_a_point_at_the_lens_prints_no_warning(recwarn):
    import warnings

    from interfuser_lite.checks import lesson02
    def naive(points, cam):   # divides by the depth with no guard: the lens point gives 0/0
        c = cam.to_camera(points)
        uv = np.stack([cam.cx - cam.fx * c[:, 1] / c[:, 0], cam.cy - cam.fx * c[:, 2] / c[:, 0]], axis=1)
        uv[c[:, 0] <= 0] = np.nan
        return uv, c[:, 0]

    warnings.simplefilter("always")
    result = lesson02.check.project_points(naive)
    assert result.outcome == "correct", str(result)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
