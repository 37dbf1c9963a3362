"""Lesson 01's checks (interfuser_lite.checks.lesson01) are tested like code.

Each test below feeds a check one mistake a learner is likely to make and asserts the outcome and
the "Likely mistake: ..." line that names it (the table of docs/CHECKS.md lists them). CASES holds
the references and the wrong answers that need no diagnosis; the generic tests of
tests/test_checks.py run them (the reference passes, the stub is "not attempted").
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed

from interfuser_lite import bev
from interfuser_lite.checks import lesson01

check = lesson01.check


# ---------------------------------------------------------------- the references, as the notebook calls them
def _point_cells_reference(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25):
    row, col = bev.BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m).cell_of(points[:, 0],
                                                                                               points[:, 1])
    return np.stack([row, col], axis=1)


def _bev_counts_reference(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2):
    return bev.bev_counts(points, bev.BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m),
                          split_height_m)


def _bev_histogram_reference(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2, clip=5.0):
    return bev.bev_histogram(points, ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m,
                             split_height_m=split_height_m, clip=clip)


# ---------------------------------------------------------------- task 1: point_cells
def _cells(kind: str):
    def point_cells(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25):
        x, y = points[:, 0].astype(np.float64), points[:, 1].astype(np.float64)
        rows, cols = np.floor((ahead_m - x) / cell_m), np.floor((half_width_m - y) / cell_m)
        if kind == "from_ego":
            rows = np.floor(x / cell_m)
        if kind == "rows_upside_down":     # the far edge put at the bottom, as in a plot with the origin low
            rows = round(ahead_m / cell_m) - 1 - rows
        if kind == "cols_flipped":
            cols = np.floor((y + half_width_m) / cell_m)
        if kind == "trunc":
            rows, cols = ((ahead_m - x) / cell_m).astype(np.int64), ((half_width_m - y) / cell_m).astype(np.int64)
        if kind == "round":
            rows, cols = np.round((ahead_m - x) / cell_m), np.round((half_width_m - y) / cell_m)
        if kind == "no_cell":
            rows, cols = np.floor(ahead_m - x), np.floor(half_width_m - y)
        out = np.stack([cols, rows] if kind == "swapped" else [rows, cols], axis=1)
        if kind == "filtered":
            out = out[(out[:, 0] >= 0) & (out[:, 1] >= 0)]
        return out if kind == "float" else out.astype(np.int64)
    return point_cells


def test_point_cells_row_and_column_swapped():
    assert_diagnosed(check.point_cells(_cells("swapped")), "wrong_values", "entries are swapped")


def test_point_cells_rows_counted_from_the_ego():
    assert_diagnosed(check.point_cells(_cells("from_ego")), "wrong_values", "rows count from the ego")


def test_point_cells_rows_upside_down():
    assert_diagnosed(check.point_cells(_cells("rows_upside_down")), "wrong_values", "rows look flipped")


def test_point_cells_columns_from_the_right():
    assert_diagnosed(check.point_cells(_cells("cols_flipped")), "wrong_values", "columns look flipped")


def test_point_cells_astype_truncates():
    assert_diagnosed(check.point_cells(_cells("trunc")), "wrong_values", "rounds towards zero")


def test_point_cells_rounded_to_nearest():
    assert_diagnosed(check.point_cells(_cells("round")), "wrong_values", "rounded to the nearest cell")


def test_point_cells_not_divided_by_cell_size():
    assert_diagnosed(check.point_cells(_cells("no_cell")), "wrong_values", "divide by cell_m")


def test_point_cells_outside_points_dropped():
    assert_diagnosed(check.point_cells(_cells("filtered")), "wrong_shape", "keep every point")


def test_point_cells_float_cells():
    assert_diagnosed(check.point_cells(_cells("float")), "wrong_dtype", "np.floor returns floats")


# ---------------------------------------------------------------- task 2: bev_counts
def _counts(kind: str):
    """bev_counts as the notebook writes it (on the correct point_cells), with the mistake `kind`."""
    def bev_counts(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2):
        H, W = int(round(ahead_m / cell_m)), int(round(2 * half_width_m / cell_m))
        if kind == "half_width":
            W = int(round(half_width_m / cell_m))
        cells = (_point_cells_reference(points) if kind == "grid_not_passed"
                 else _point_cells_reference(points, ahead_m, half_width_m, cell_m))
        row, col = cells[:, 0], cells[:, 1]
        if kind == "clamped":
            row, col, inside = np.clip(row, 0, H - 1), np.clip(col, 0, W - 1), np.ones(len(points), bool)
        elif kind == "no_filter":
            inside = np.ones(len(points), bool)
        elif kind == "upper_bounds_only":
            inside = (row < H) & (col < W)
        else:
            inside = (row >= 0) & (row < H) & (col >= 0) & (col < W)
        z = points[inside, 2]
        channel = (z >= split_height_m if kind == "split_inclusive_above" else z > split_height_m).astype(np.int64)
        counts = np.zeros((2, H, W), dtype=np.int64)
        if kind == "fancy_index":           # counts a cell shared by several points once
            counts[channel, row[inside], col[inside]] += 1
        elif kind == "skips_last":
            np.add.at(counts, (channel[:-1], row[inside][:-1], col[inside][:-1]), 1)
        else:
            np.add.at(counts, (channel, row[inside], col[inside]), 1)
        if kind == "channels_swapped":
            return counts[::-1]
        if kind == "transposed":
            return counts.transpose(0, 2, 1)
        if kind == "rows_flipped":
            return counts[:, ::-1]
        return counts
    return bev_counts


def test_bev_counts_channels_swapped():
    assert_diagnosed(check.bev_counts(_counts("channels_swapped")), "wrong_values", "channels are swapped")


def test_bev_counts_rows_and_columns_transposed():
    assert_diagnosed(check.bev_counts(_counts("transposed")), "wrong_values", "transposed")


def test_bev_counts_rows_flipped():
    assert_diagnosed(check.bev_counts(_counts("rows_flipped")), "wrong_values", "rows look flipped")


def test_bev_counts_point_at_the_split_counted_above():
    assert_diagnosed(check.bev_counts(_counts("split_inclusive_above")), "wrong_values",
                     "exactly at the split height belongs below")


def test_bev_counts_outside_points_clamped_onto_the_border():
    assert_diagnosed(check.bev_counts(_counts("clamped")), "wrong_values", "must be dropped, not piled")


def test_bev_counts_outside_points_not_dropped():
    assert_diagnosed(check.bev_counts(_counts("no_filter")), "crashed", "points outside the grid must be dropped")


def test_bev_counts_negative_cells_wrap_around():
    assert_diagnosed(check.bev_counts(_counts("upper_bounds_only")), "wrong_values", "NEGATIVE rows or columns")


def test_bev_counts_shared_cell_counted_once():
    assert_diagnosed(check.bev_counts(_counts("fancy_index")), "wrong_values", "np.add.at")


def test_bev_counts_grid_half_as_wide():
    assert_diagnosed(check.bev_counts(_counts("half_width")), "wrong_shape", "2 * half_width_m wide")


def test_bev_counts_point_cells_without_the_grid():
    assert_diagnosed(check.bev_counts(_counts("grid_not_passed")), "wrong_values",
                     "point_cells was called without the grid")


# ---------------------------------------------------------------- task 3: bev_histogram
def _histogram(kind: str):
    def bev_histogram(points, ahead_m=28.0, half_width_m=14.0, cell_m=0.25, split_height_m=0.2, clip=5.0):
        if kind == "grid_not_passed":
            counts = _bev_counts_reference(points, split_height_m=split_height_m)
        elif kind == "split_not_passed":
            counts = _bev_counts_reference(points, ahead_m, half_width_m, cell_m)
        else:
            counts = _bev_counts_reference(points, ahead_m, half_width_m, cell_m, split_height_m)
        counts = counts.astype(np.float64)
        c = 5.0 if kind == "fixed_clip" else clip
        below, above = {"no_clip": counts / c, "no_normalise": np.minimum(counts, c)}.get(kind,
                                                                                          np.minimum(counts, c) / c)
        total = np.minimum(counts.sum(0), c) / c if kind == "total_clipped" else below + above
        if kind == "clip_after_normalising":
            below, above = np.minimum(counts / c, c)
            total = below + above
        out = np.stack([below, above, total]).astype(np.float32)
        if kind == "two_channels":
            return out[:2]
        if kind == "rows_flipped":
            return np.ascontiguousarray(out[:, ::-1])
        if kind == "channels_swapped":
            return out[[1, 0, 2]]
        if kind == "transposed":
            return np.ascontiguousarray(out.transpose(0, 2, 1))
        return out.astype(np.float64) if kind == "float64" else out
    return bev_histogram


def test_bev_histogram_counts_not_clipped():
    assert_diagnosed(check.bev_histogram(_histogram("no_clip")), "wrong_values", "forget to clip")


def test_bev_histogram_clipped_after_dividing():
    assert_diagnosed(check.bev_histogram(_histogram("clip_after_normalising")), "wrong_values",
                     "clip the counts at `clip` before dividing")


def test_bev_histogram_not_normalised():
    assert_diagnosed(check.bev_histogram(_histogram("no_normalise")), "wrong_values", "divide by the clip")


def test_bev_histogram_total_channel_clipped_again():
    assert_diagnosed(check.bev_histogram(_histogram("total_clipped")), "wrong_values", "sum of the two clipped")


def test_bev_histogram_total_channel_missing():
    assert_diagnosed(check.bev_histogram(_histogram("two_channels")), "wrong_shape", "total channel is missing")


def test_bev_histogram_rows_flipped():
    assert_diagnosed(check.bev_histogram(_histogram("rows_flipped")), "wrong_values", "rows look flipped")


def test_bev_histogram_below_and_above_swapped():
    assert_diagnosed(check.bev_histogram(_histogram("channels_swapped")), "wrong_values",
                     "below and above channels are swapped")


def test_bev_histogram_rows_and_columns_transposed():
    assert_diagnosed(check.bev_histogram(_histogram("transposed")), "wrong_values", "transposed")


def test_bev_histogram_grid_not_passed_on():
    assert_diagnosed(check.bev_histogram(_histogram("grid_not_passed")), "wrong_shape",
                     "grid was not passed on to bev_counts")


def test_bev_histogram_split_not_passed_on():
    assert_diagnosed(check.bev_histogram(_histogram("split_not_passed")), "wrong_values",
                     "split_height_m was not passed on")


def test_bev_histogram_fixed_clip():
    assert_diagnosed(check.bev_histogram(_histogram("fixed_clip")), "wrong_values", "use the `clip` argument")


CASES = {
    "point_cells": (_point_cells_reference, []),
    "bev_counts": (_bev_counts_reference, [
        (_counts("skips_last"), "wrong_values", "1 of"),   # one point lost: located, nothing to name
    ]),
    "bev_histogram": (_bev_histogram_reference, [
        (_histogram("float64"), "wrong_dtype", "float32"),
    ]),
}
