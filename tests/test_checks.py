"""The exercise checks are tested like code (interfuser_lite.checks).

Every check: passes the reference, reports not attempted on the stub, and fails each
enumerated plausible wrong answer with its intended outcome and message. The cases of lessons
00-02 are below; those of the later lessons are the CASES of tests/test_checks_lessonNN.py, run
here by the same tests.
"""
from __future__ import annotations

import importlib
import json
import time
from pathlib import Path

import numpy as np
import pytest

from interfuser_lite import bev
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


# Each case: (exercise, wrong answer, expected outcome, a phrase the message must contain).
def _point_cells_reference(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25):
    grid = bev.BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m)
    row, col = grid.cell_of(points[:, 0], points[:, 1])
    return np.stack([row, col], axis=1)


def _bev_counts_reference(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2):
    grid = bev.BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m)
    return bev.bev_counts(points, grid, split_height_m)


def _bev_histogram_reference(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2, clip=5.0):
    return bev.bev_histogram(points, ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m,
                             split_height_m=split_height_m, clip=clip)


def _cells_variant(kind):
    def fn(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25):
        x, y = points[:, 0].astype(np.float64), points[:, 1].astype(np.float64)
        if kind == "swapped":
            return _point_cells_reference(points, ahead_m, half_width_m, cell_m)[:, ::-1]
        if kind == "from_ego":
            return np.stack([np.floor(x / cell_m), np.floor((half_width_m - y) / cell_m)], 1).astype(np.int64)
        if kind == "cols_flipped":
            rows, cols = np.floor((ahead_m - x) / cell_m), np.floor((y + half_width_m) / cell_m)
            return np.stack([rows, cols], 1).astype(np.int64)
        if kind == "trunc":
            return np.stack([(ahead_m - x) / cell_m, (half_width_m - y) / cell_m], 1).astype(np.int64)
        if kind == "round":
            return np.round(np.stack([(ahead_m - x) / cell_m, (half_width_m - y) / cell_m], 1)).astype(np.int64)
        if kind == "no_cell":
            return np.floor(np.stack([ahead_m - x, half_width_m - y], 1)).astype(np.int64)
        if kind == "filtered":
            rc = _point_cells_reference(points, ahead_m, half_width_m, cell_m)
            return rc[(rc[:, 0] >= 0) & (rc[:, 1] >= 0)]
        if kind == "float":
            return _point_cells_reference(points, ahead_m, half_width_m, cell_m).astype(np.float64)
        raise AssertionError(kind)
    return fn


def _counts_variant(kind):
    def fn(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2):
        grid = dict(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m)
        ref = _bev_counts_reference(points, split_height_m=split_height_m, **grid)
        if kind == "channels_swapped":
            return ref[::-1]
        if kind == "transposed":
            return ref.transpose(0, 2, 1)
        if kind == "rows_flipped":
            return ref[:, ::-1]
        if kind == "split_strict":
            return _bev_counts_reference(points, split_height_m=split_height_m - 1e-6, **grid)
        if kind == "clamped":
            H, W = ref.shape[1:]
            rc = _point_cells_reference(points, **grid)
            out = np.zeros_like(ref)
            np.add.at(out, ((points[:, 2] > split_height_m).astype(int), np.clip(rc[:, 0], 0, H - 1),
                            np.clip(rc[:, 1], 0, W - 1)), 1)
            return out
        if kind == "fancy_index":  # counts[c, r, k] += 1 counts a shared cell once
            return (ref > 0).astype(np.int32)
        if kind == "skips_last":  # for i in range(len(points) - 1)
            return _bev_counts_reference(points[:-1], split_height_m=split_height_m, **grid)
        raise AssertionError(kind)
    return fn


def _histogram_variant(kind):
    def fn(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2, clip=5.0):
        grid = dict(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m)
        counts = _bev_counts_reference(points, split_height_m=split_height_m, **grid).astype(np.float32)
        ref = _bev_histogram_reference(points, split_height_m=split_height_m, clip=clip, **grid)
        clipped = np.minimum(counts, clip)
        if kind == "no_clip":
            return np.concatenate([counts / clip, counts.sum(0, keepdims=True) / clip]).astype(np.float32)
        if kind == "no_normalise":
            return np.concatenate([clipped, clipped.sum(0, keepdims=True)]).astype(np.float32)
        if kind == "total_clipped":
            total = np.minimum(counts.sum(0, keepdims=True), clip)
            return np.concatenate([clipped / clip, total / clip]).astype(np.float32)
        if kind == "two_channels":
            return ref[:2]
        if kind == "rows_flipped":
            return np.ascontiguousarray(ref[:, ::-1])
        if kind == "float64":
            return ref.astype(np.float64)
        if kind == "fixed_clip":  # ignores the clip argument
            return _bev_histogram_reference(points, split_height_m=split_height_m, clip=5.0, **grid)
        raise AssertionError(kind)
    return fn


def _project_reference(points, camera):
    return camera.project(points)


def _project_variant(kind):
    def fn(points, camera):
        p = np.asarray(points, dtype=np.float64)
        yaw = -camera.yaw_rad if kind == "yaw_sign" else camera.yaw_rad
        if kind == "no_mount":
            dx, dy, dz = p[:, 0], p[:, 1], p[:, 2]
        else:
            dx, dy, dz = p[:, 0] - camera.x_m, p[:, 1] - camera.y_m, p[:, 2] - camera.z_m
        fwd = np.cos(yaw) * dx + np.sin(yaw) * dy
        left = -np.sin(yaw) * dx + np.cos(yaw) * dy
        fx = 0.5 * camera.width / np.tan(np.radians(camera.fov_deg if kind == "full_fov" else camera.fov_deg / 2))
        cx, cy = (camera.width / 2, camera.height / 2) if kind == "half_pixel" else (camera.cx, camera.cy)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cx + fx * left / fwd if kind == "mirrored" else cx - fx * left / fwd
            v = cy + fx * dz / fwd if kind == "upside_down" else cy - fx * dz / fwd
        uv = np.stack([u, v], 1)
        if kind != "no_nan":
            uv[fwd <= 0] = np.nan
        depth = np.sqrt(fwd ** 2 + left ** 2 + dz ** 2) if kind == "euclidean" else fwd
        if kind == "uv_only":
            return uv
        return uv, depth
    return fn


def _resize_variant(kind):
    import cv2

    def fn(image, shorter):
        h, w = image.shape[:2]
        s = shorter / min(h, w)
        size = (int(round(w * s)), int(round(h * s)))
        if kind == "squashed":
            return cv2.resize(image, (shorter, shorter), interpolation=cv2.INTER_AREA)
        if kind == "swapped":
            return cv2.resize(image, size[::-1], interpolation=cv2.INTER_AREA)
        if kind == "linear":
            return cv2.resize(image, size)
        if kind == "nearest":
            return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST)
        raise AssertionError(kind)
    return fn


def _crop_variant(kind):
    def fn(image, side):
        h, w = image.shape[:2]
        if kind == "top_left":
            return image[:side, :side]
        if kind == "ceil":
            top, left = -(-(h - side) // 2), -(-(w - side) // 2)
            return image[top:top + side, left:left + side]
        if kind == "no_value_error":
            top, left = max(0, (h - side) // 2), max(0, (w - side) // 2)
            return image[top:top + side, left:left + side]
        raise AssertionError(kind)
    return fn


def _focus_variant(kind):
    import cv2

    from interfuser_lite import preprocess

    def fn(front, crop_px):
        if kind == "resized_first":
            return preprocess.centre_crop(preprocess.resize_shorter(front, 128), crop_px)
        if kind == "top_left":
            return front[:crop_px, :crop_px]
        if kind == "squashed":
            return cv2.resize(front, (crop_px, crop_px), interpolation=cv2.INTER_AREA)
        raise AssertionError(kind)
    return fn


def _preprocess(name):
    from interfuser_lite import preprocess

    return getattr(preprocess, name)


def _to_ego_reference(points_world, ego_xy, ego_yaw_rad):
    from interfuser_lite.world.geometry import world_to_ego

    return world_to_ego(points_world, ego_xy, ego_yaw_rad)


def _to_ego_variant(kind):
    def fn(points_world, ego_xy, ego_yaw_rad):
        d = np.asarray(points_world, dtype=np.float64) - (0 if kind == "no_translation" else np.asarray(ego_xy))
        yaw = np.radians(ego_yaw_rad) if kind == "degrees" else ego_yaw_rad
        c, s = np.cos(yaw), np.sin(yaw)
        if kind == "wrong_rotation":
            return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], 1)
        out = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)
        return out[:, ::-1] if kind == "swapped" else out
    return fn


CASES = {
    "lesson00": {
        "to_ego_frame": (_to_ego_reference, [
            (_to_ego_variant("wrong_rotation"), "wrong_values", "rotation goes the wrong way"),
            (_to_ego_variant("no_translation"), "wrong_values", "subtract the ego position"),
            (_to_ego_variant("swapped"), "wrong_values", "x and y are swapped"),
            (_to_ego_variant("degrees"), "wrong_values", "radians already"),
        ]),
    },
    "lesson01": {
        "point_cells": (_point_cells_reference, [
            (_cells_variant("swapped"), "wrong_values", "entries are swapped"),
            (_cells_variant("from_ego"), "wrong_values", "rows count from the ego"),
            (_cells_variant("cols_flipped"), "wrong_values", "columns look flipped"),
            (_cells_variant("trunc"), "wrong_values", "rounds towards zero"),
            (_cells_variant("round"), "wrong_values", "round down"),
            (_cells_variant("no_cell"), "wrong_values", "divide by cell_m"),
            (_cells_variant("filtered"), "wrong_shape", "keep every point"),
            (_cells_variant("float"), "wrong_dtype", "integer dtype"),
        ]),
        "bev_counts": (_bev_counts_reference, [
            (_counts_variant("channels_swapped"), "wrong_values", "channels are swapped"),
            (_counts_variant("transposed"), "wrong_values", "transposed"),
            (_counts_variant("rows_flipped"), "wrong_values", "rows look flipped"),
            (_counts_variant("split_strict"), "wrong_values", "exactly at the split height"),
            (_counts_variant("clamped"), "wrong_values", "must be dropped"),
            (_counts_variant("fancy_index"), "wrong_values", "np.add.at"),
            (_counts_variant("skips_last"), "wrong_values", "off by more than"),
        ]),
        "bev_histogram": (_bev_histogram_reference, [
            (_histogram_variant("no_clip"), "wrong_values", "forget to clip"),
            (_histogram_variant("no_normalise"), "wrong_values", "divide by the clip"),
            (_histogram_variant("total_clipped"), "wrong_values", "sum of the two clipped"),
            (_histogram_variant("two_channels"), "wrong_shape", "total channel is missing"),
            (_histogram_variant("rows_flipped"), "wrong_values", "rows look flipped"),
            (_histogram_variant("float64"), "wrong_dtype", "float32"),
            (_histogram_variant("fixed_clip"), "wrong_values", "off by more than"),
        ]),
    },
    "lesson02": {
        "project_points": (_project_reference, [
            (_project_variant("yaw_sign"), "wrong_values", "rotation has the wrong sign"),
            (_project_variant("mirrored"), "wrong_values", "mirrored left-right"),
            (_project_variant("upside_down"), "wrong_values", "upside down"),
            (_project_variant("no_mount"), "wrong_values", "mount position"),
            (_project_variant("full_fov"), "wrong_values", "HALF field of view"),
            (_project_variant("half_pixel"), "wrong_values", "half a pixel"),
            (_project_variant("no_nan"), "wrong_values", "must get NaN"),
            (_project_variant("euclidean"), "wrong_values", "along the camera's optical axis"),
            (_project_variant("uv_only"), "wrong_type", "Return two arrays"),
        ]),
        "resize_shorter": (_preprocess("resize_shorter"), [
            (_resize_variant("squashed"), "wrong_shape", "squashed"),
            (_resize_variant("swapped"), "wrong_shape", "(width, height)"),
            (_resize_variant("linear"), "wrong_values", "INTER_AREA"),
            (_resize_variant("nearest"), "wrong_values", "nearest-neighbour"),
        ]),
        "centre_crop": (_preprocess("centre_crop"), [
            (_crop_variant("top_left"), "wrong_values", "top-left corner"),
            (_crop_variant("ceil"), "wrong_values", "off by one pixel"),
            (_crop_variant("no_value_error"), "wrong_values", "should raise ValueError"),
        ]),
        "focus_view": (_preprocess("centre_crop"), [
            (_focus_variant("resized_first"), "wrong_values", "RAW front image"),
            (_focus_variant("top_left"), "wrong_values", "CENTRE of the front image"),
            (_focus_variant("squashed"), "wrong_values", "crop, do not scale"),
        ]),
    },
}


# Cases of lesson modules that exist (a lesson's cases may be written before its module lands).
CASES = {m: ex for m, ex in CASES.items() if m in LESSON_MODULES}


def _every_case() -> dict:
    """These cases and those of the per-lesson files (tests/test_checks_lessonNN.py): {module: {exercise:
    (reference, [(wrong answer, outcome, phrase)])}}. The generic tests below run every one of them."""
    import sys

    sys.path.insert(0, str(REPO / "tests"))
    cases = dict(CASES)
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
    every = _every_case()
    assert set(every) == set(LESSON_MODULES), f"check modules without cases: {set(LESSON_MODULES) - set(every)}"
    for module_name, exercises in every.items():
        module = importlib.import_module(f"interfuser_lite.checks.{module_name}")
        assert set(exercises) == set(module.lesson.exercises), module_name
        for name, (_, wrongs) in exercises.items():
            assert len(wrongs) >= 3, f"{module_name}.{name}: enumerate at least three wrong answers"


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
