"""Lesson 07's checks (interfuser_lite.checks.lesson07) are tested like code.

Each check passes the reference, reports not attempted on the stub, and fails each
plausible wrong answer below with its intended outcome and message.
The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
Below them, one test per diagnosed mistake (the rows of docs/CHECKS.md): it feeds the check that
wrong answer and asserts the outcome and the mistake its "Likely mistake" line names.
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed as _likely  # the shared diagnosis assertion

from interfuser_lite.checks import lesson07
from interfuser_lite.driving import decode


# ---------------------------------------------------------------- local maxima
def _maxima(neighbours=8, before=">", after=">=", wrap=False, skip=None, outside=-np.inf):
    offsets = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]
    if neighbours == 4:
        offsets = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if skip is not None:
        offsets.remove(skip)

    def local_maxima(prob):
        H, W = prob.shape
        padded = np.pad(prob, 1, constant_values=outside)
        out = np.ones_like(prob, dtype=bool)
        for di, dj in offsets:
            nb = np.roll(prob, (-di, -dj), axis=(0, 1)) if wrap else padded[1 + di:1 + di + H, 1 + dj:1 + dj + W]
            op = before if (di < 0 or (di == 0 and dj < 0)) else after
            out &= (prob > nb) if op == ">" else (prob >= nb)
        return out
    return local_maxima


def _object_cells(kind):
    def object_cells(prob, threshold1=0.9, threshold2=0.5):
        is_max = decode.local_maxima(prob)
        if kind == "and":
            return (prob > threshold1) & ((prob > threshold2) & is_max)
        if kind == "ge":
            return (prob >= threshold1) | ((prob >= threshold2) & is_max)
        if kind == "ge1":
            return (prob >= threshold1) | ((prob > threshold2) & is_max)
        if kind == "ge2":
            return (prob > threshold1) | ((prob >= threshold2) & is_max)
        if kind == "swapped":
            return (prob > threshold2) | ((prob > threshold1) & is_max)
        if kind == "no_max":
            return (prob > threshold1) | (prob > threshold2)
        if kind == "only2":
            return (prob > threshold2) & is_max
        if kind == "defaults":   # ignores the thresholds passed in
            return (prob > 0.9) | ((prob > 0.5) & is_max)
        if kind == "no_threshold2":
            return (prob > threshold1) | is_max
        if kind == "only1":
            return prob > threshold1
        raise AssertionError(kind)
    return object_cells


def _object_cells_reference(prob, threshold1=0.9, threshold2=0.5):
    return (prob > threshold1) | ((prob > threshold2) & decode.local_maxima(prob))


# ---------------------------------------------------------------- cell boxes
def _cell_boxes_reference(density_si, rows, cols):
    cells = density_si[rows, cols]
    x = 17.5 - rows + cells[:, 1]
    y = 9.5 - cols + cells[:, 2]
    hl, hw = np.abs(cells[:, 4]), np.abs(cells[:, 5])
    scale = np.where(2 * hw < 1.2, 2.0, 1.0)
    return np.stack([x, y, cells[:, 3], 2 * hl * scale, 2 * hw * scale], axis=1)


def _cell_boxes(kind):
    def cell_boxes(density_si, rows, cols):
        cells = density_si[rows, cols]
        ox, oy = (cells[:, 2], cells[:, 1]) if kind == "offsets_swapped" else (cells[:, 1], cells[:, 2])
        if kind == "no_offsets":
            ox, oy = 0.0, 0.0
        r, c = (cols, rows) if kind == "rows_cols_swapped" else (rows, cols)
        x0 = 18.0 if kind == "cell_edge" else 17.5
        x = x0 - r + ox
        y = (c - 9.5 if kind == "y_right" else 9.5 - c) + oy
        heading = -cells[:, 3] if kind == "heading_flipped" else cells[:, 3]
        if kind == "degrees":
            heading = np.deg2rad(heading)
        hl, hw = (cells[:, 4], cells[:, 5]) if kind == "no_abs" else (np.abs(cells[:, 4]), np.abs(cells[:, 5]))
        small = (1 if kind == "half_width_rule" else 2) * np.abs(cells[:, 5]) < 1.2
        scales = {"no_enlarge": np.ones_like(hl), "enlarge_all": np.full_like(hl, 2.0)}
        scale = scales.get(kind, np.where(small, 2.0, 1.0))
        k = 1.0 if kind == "half" else 2.0
        out = np.stack([x, y, heading, k * hl * scale, k * hw * scale], axis=1)
        if kind == "list":
            return out.tolist()
        return out
    return cell_boxes


CASES = {
    "local_maxima": (decode.local_maxima, [
        (_maxima(neighbours=4), "wrong_values", "include the diagonals"),
        (_maxima(before=">=", after=">="), "wrong_values", "BOTH maxima"),
        (_maxima(before=">", after=">"), "wrong_values", "NEITHER a maximum"),
        (_maxima(before=">=", after=">"), "wrong_values", "keeps the LAST"),
        (_maxima(wrap=True), "wrong_values", "wraps around"),
        (_maxima(skip=(1, 1)), "wrong_values", "checks 7"),
        (_maxima(skip=(-1, 1)), "wrong_values", "checks 7"),
    ]),
    "object_cells": (_object_cells_reference, [
        (_object_cells("and"), "wrong_values", "joined the two criteria with AND"),
        (_object_cells("ge"), "wrong_values", "strict (`>`)"),
        (_object_cells("ge2"), "wrong_values", "criterion 2 is strict"),
        (_object_cells("swapped"), "wrong_values", "thresholds swapped"),
        (_object_cells("no_max"), "wrong_values", "local maximum as well"),
        (_object_cells("only2"), "wrong_values", "criterion 1 is missing"),
        (_object_cells("defaults"), "wrong_values", "off by more than"),
    ]),
    "cell_boxes": (_cell_boxes_reference, [
        (_cell_boxes("offsets_swapped"), "wrong_values", "offsets are added to the wrong axes"),
        (_cell_boxes("heading_flipped"), "wrong_values", "heading has the wrong sign"),
        (_cell_boxes("y_right"), "wrong_values", "your y points right"),
        (_cell_boxes("half"), "wrong_values", "HALF the length"),
        (_cell_boxes("no_enlarge"), "wrong_values", "enlarged x2"),
        (_cell_boxes("enlarge_all"), "wrong_values", "cars are enlarged too"),
        (_cell_boxes("no_abs"), "wrong_values", "np.abs"),
        (_cell_boxes("list"), "wrong_type", "np.asarray"),
    ]),
}


def test_library_decoder_agrees_with_the_exercises():
    """The lesson's three steps composed are decode.decode_density (on a seeded map)."""
    m, rows, cols = lesson07._box_map(11, 30)
    m[..., 0] = np.round(np.random.default_rng(0).uniform(0, 1, (20, 20)) * 20) / 20
    hit = _object_cells_reference(m[..., 0])
    r, c = np.nonzero(hit)
    det = decode.decode_density(m)
    np.testing.assert_allclose(det.boxes(), _cell_boxes_reference(m, r, c), atol=1e-9)


# ---------------------------------------------------------------- local_maxima: each diagnosed mistake
def test_local_maxima_four_neighbours():
    _likely(lesson07.check.local_maxima(_maxima(neighbours=4)), "wrong_values", "include the diagonals")


def test_local_maxima_ties_both_maxima():
    _likely(lesson07.check.local_maxima(_maxima(before=">=", after=">=")), "wrong_values", "BOTH maxima")


def test_local_maxima_ties_neither_maximum():
    _likely(lesson07.check.local_maxima(_maxima(before=">", after=">")), "wrong_values", "NEITHER a maximum")


def test_local_maxima_ties_keep_the_last():
    _likely(lesson07.check.local_maxima(_maxima(before=">=", after=">")), "wrong_values", "keeps the LAST")


def test_local_maxima_wraps_around_the_edges():
    _likely(lesson07.check.local_maxima(_maxima(wrap=True)), "wrong_values", "wraps around")


def test_local_maxima_seven_neighbours():
    for skip in ((1, 1), (-1, 1), (0, -1)):
        _likely(lesson07.check.local_maxima(_maxima(skip=skip)), "wrong_values", "checks 7")


def test_local_maxima_padded_with_zero():
    _likely(lesson07.check.local_maxima(_maxima(outside=0.0)), "wrong_values", "padded with 0")


# ---------------------------------------------------------------- object_cells: each diagnosed mistake
def test_object_cells_criteria_joined_with_and():
    _likely(lesson07.check.object_cells(_object_cells("and")), "wrong_values", "joined the two criteria with AND")


def test_object_cells_comparisons_not_strict():
    _likely(lesson07.check.object_cells(_object_cells("ge")), "wrong_values", "strict (`>`)")
    _likely(lesson07.check.object_cells(_object_cells("ge1")), "wrong_values", "criterion 1 is strict")
    _likely(lesson07.check.object_cells(_object_cells("ge2")), "wrong_values", "criterion 2 is strict")


def test_object_cells_thresholds_swapped():
    _likely(lesson07.check.object_cells(_object_cells("swapped")), "wrong_values", "thresholds swapped")


def test_object_cells_local_maximum_forgotten():
    _likely(lesson07.check.object_cells(_object_cells("no_max")), "wrong_values", "local maximum as well")


def test_object_cells_criterion_1_missing():
    _likely(lesson07.check.object_cells(_object_cells("only2")), "wrong_values", "criterion 1 is missing")


def test_object_cells_threshold2_forgotten():
    _likely(lesson07.check.object_cells(_object_cells("no_threshold2")), "wrong_values", "lost its threshold")


def test_object_cells_criterion_2_missing():
    _likely(lesson07.check.object_cells(_object_cells("only1")), "wrong_values", "criterion 2 is missing")


def test_object_cells_default_thresholds():
    _likely(lesson07.check.object_cells(_object_cells("defaults")), "wrong_values", "default thresholds")


# ---------------------------------------------------------------- cell_boxes: each diagnosed mistake
def test_cell_boxes_offsets_swapped():
    _likely(lesson07.check.cell_boxes(_cell_boxes("offsets_swapped")), "wrong_values", "wrong axes")


def test_cell_boxes_heading_flipped():
    _likely(lesson07.check.cell_boxes(_cell_boxes("heading_flipped")), "wrong_values", "heading has the wrong sign")


def test_cell_boxes_y_points_right():
    _likely(lesson07.check.cell_boxes(_cell_boxes("y_right")), "wrong_values", "your y points right")


def test_cell_boxes_rows_and_columns_swapped():
    _likely(lesson07.check.cell_boxes(_cell_boxes("rows_cols_swapped")), "wrong_values", "rows and columns are swapped")


def test_cell_boxes_half_extents():
    _likely(lesson07.check.cell_boxes(_cell_boxes("half")), "wrong_values", "HALF the length")


def test_cell_boxes_small_objects_not_enlarged():
    _likely(lesson07.check.cell_boxes(_cell_boxes("no_enlarge")), "wrong_values", "enlarged x2")


def test_cell_boxes_cars_enlarged():
    _likely(lesson07.check.cell_boxes(_cell_boxes("enlarge_all")), "wrong_values", "cars are enlarged too")
    _likely(lesson07.check.cell_boxes(_cell_boxes("half_width_rule")), "wrong_values", "FULL width")


def test_cell_boxes_negative_extents():
    _likely(lesson07.check.cell_boxes(_cell_boxes("no_abs")), "wrong_values", "np.abs")


def test_cell_boxes_heading_as_degrees():
    _likely(lesson07.check.cell_boxes(_cell_boxes("degrees")), "wrong_values", "already in radians")


def test_cell_boxes_offsets_forgotten():
    _likely(lesson07.check.cell_boxes(_cell_boxes("no_offsets")), "wrong_values", "add the offsets")


def test_cell_boxes_cell_edge_not_centre():
    _likely(lesson07.check.cell_boxes(_cell_boxes("cell_edge")), "wrong_values", "half a cell (0.5 m) off")
