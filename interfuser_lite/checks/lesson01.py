"""Checks for lesson 01, LiDAR to a bird's-eye view (reference: `interfuser_lite.bev`).

    from interfuser_lite.checks.lesson01 import check, hint, solution
    check.point_cells(point_cells)
"""
from __future__ import annotations

import numpy as np

from interfuser_lite import bev
from interfuser_lite.checks._core import Diagnosis, Lesson, call, crash_diagnoses, expect, expect_array

lesson = Lesson(1)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

# Grids the checks use: the lesson's default, and a non-square one so that swapped
# axes show up as a wrong shape rather than as wrong values.
DEFAULT_GRID = dict(ahead_m=28.0, half_width_m=14.0, cell_m=0.25)
ODD_GRID = dict(ahead_m=20.0, half_width_m=12.0, cell_m=0.5)   # H = 40 rows, W = 48 columns
# The split the checks pass: 0.25 m is exact in float32 (0.2 is not, and float32 0.2 > float64
# 0.2), so a learner comparing float32 heights gets the reference's answer.
SPLIT_M = 0.25


def _cloud(seed: int, n: int, grid: dict, margin_m: float = 4.0, on_edges: bool = True) -> np.ndarray:
    """A seeded (n, 4) cloud over the grid and beyond it, with points exactly on cell edges.

    z is spread over [-0.5, 3] m and includes points exactly at SPLIT_M, so that `<=`
    versus `<` matters.
    """
    rng = np.random.default_rng(seed)
    a, h, c = grid["ahead_m"], grid["half_width_m"], grid["cell_m"]
    x = rng.uniform(-margin_m, a + margin_m, n)
    y = rng.uniform(-h - margin_m, h + margin_m, n)
    z = rng.uniform(-0.5, 3.0, n)
    if on_edges:  # a fifth of the points sit exactly on grid lines (cells include their far/left edge)
        k = n // 5
        x[:k] = c * rng.integers(-4, int(a / c) + 4, k)
        y[:k] = c * rng.integers(-int(h / c) - 4, int(h / c) + 4, k)
        z[: n // 10] = SPLIT_M
    return _exact(np.stack([x, y, z, rng.uniform(0, 1, n)], axis=1))


def _exact(points: np.ndarray) -> np.ndarray:
    """Snap to 1/1024 m: such coordinates, differences and divisions by the power-of-two
    cell sizes used here are exact in float32 and float64 alike, so a learner computing in
    either precision gets the same cells as the reference."""
    return (np.round(points * 1024.0) / 1024.0).astype(np.float32)


def _dense_cloud(seed: int, grid: dict) -> np.ndarray:
    """A cloud with crowded cells (counts well above the clip), like a wall or a car's side."""
    rng = np.random.default_rng(seed)
    spread = _cloud(seed, 3000, grid)
    clusters = []
    for _ in range(12):
        cx, cy = rng.uniform(2, grid["ahead_m"] - 2), rng.uniform(-grid["half_width_m"] + 2, grid["half_width_m"] - 2)
        m = int(rng.integers(50, 400))
        clusters.append(np.stack([cx + rng.normal(0, 0.4, m), cy + rng.normal(0, 0.4, m),
                                  rng.uniform(-0.1, 2.0, m), rng.uniform(0, 1, m)], axis=1))
    return _exact(np.concatenate([spread, *clusters]))


def _cells_reference(points: np.ndarray, ahead_m: float, half_width_m: float, cell_m: float) -> np.ndarray:
    grid = bev.BevGrid(ahead_m=ahead_m, half_width_m=half_width_m, cell_m=cell_m)
    row, col = grid.cell_of(points[:, 0], points[:, 1])
    return np.stack([row, col], axis=1)


def _counts_with(points: np.ndarray, grid: dict, split: float, *, rows_from_ego: bool = False,
                 split_inclusive_above: bool = False, clamp_outside: bool = False, negative_wraps: bool = False,
                 cells_grid: dict | None = None) -> np.ndarray:
    """Counts as a known mistake would compute them (for diagnoses only).

    negative_wraps: only the upper bounds are tested, so numpy counts a negative row or column
    from the end of the axis. cells_grid: the grid the cells are computed on (point_cells called
    without passing the grid on), when it is not `grid`.
    """
    g = bev.BevGrid(**grid)
    H, W = g.shape
    row, col = bev.BevGrid(**(cells_grid or grid)).cell_of(points[:, 0], points[:, 1])
    if rows_from_ego:
        row = np.floor(points[:, 0].astype(np.float64) / g.cell_m).astype(np.int64)
    if clamp_outside:
        keep = np.ones(len(points), bool)
        row, col = np.clip(row, 0, H - 1), np.clip(col, 0, W - 1)
    elif negative_wraps:
        keep = (row < H) & (col < W) & (row >= -H) & (col >= -W)
    else:
        keep = (row >= 0) & (row < H) & (col >= 0) & (col < W)
    z = points[keep, 2].astype(np.float64)
    above = (z >= split) if split_inclusive_above else (z > split)
    out = np.zeros((2, H, W), np.int64)
    np.add.at(out, (above.astype(int), row[keep], col[keep]), 1)
    return out


# ---------------------------------------------------------------- task 1
@lesson.exercise(
    "point_cells", task=1,
    hints=[
        "Row: how many whole cells lie between the far edge (x = ahead_m) and the point: "
        "(ahead_m - x) / cell_m, rounded down.",
        "Column: the same from the left edge (y = +half_width_m, since y points left): "
        "(half_width_m - y) / cell_m, rounded down.",
        "np.floor(...).astype(np.int64) rounds down for negative numbers too (astype alone rounds towards zero). "
        "Stack with np.stack([rows, cols], axis=1).",
    ],
    success="Every point now has a cell: row 0 is the far edge, column 0 the left edge, the same layout "
            "as the label grids and the model's LiDAR image, so a point's cell is one integer division away.",
    reference=bev.BevGrid.cell_of,
)
def _check_point_cells(fn):
    for seed, grid in ((0, DEFAULT_GRID), (1, ODD_GRID)):
        pts = _cloud(seed, 2000, grid)
        want = _cells_reference(pts, **grid)
        what = (f"point_cells(points, ahead_m={grid['ahead_m']}, half_width_m={grid['half_width_m']}, "
                f"cell_m={grid['cell_m']})")
        got = call(fn, pts, what=what, **grid)
        x, y = pts[:, 0].astype(np.float64), pts[:, 1].astype(np.float64)
        a, h, c = grid["ahead_m"], grid["half_width_m"], grid["cell_m"]
        diagnoses = [
            Diagnosis("np.floor returns floats: end with .astype(np.int64), since the cells index arrays.",
                      predicate=lambda g: g.dtype.kind == "f"),
            Diagnosis("the two entries are swapped: entry 0 is the row (from x, forward), entry 1 the column (from y).",
                      variant=want[:, ::-1]),
            Diagnosis("your rows count from the ego: row 0 must be the far edge, row = floor((ahead_m - x) / cell_m).",
                      variant=np.stack([np.floor(x / c), want[:, 1]], 1)),
            Diagnosis("your rows look flipped: row 0 must be the far edge (x = ahead_m), the last row at the ego.",
                      variant=np.stack([int(round(a / c)) - 1 - want[:, 0], want[:, 1]], 1)),
            Diagnosis("your columns look flipped: column 0 is the left edge, y = +half_width_m (y points left).",
                      variant=np.stack([want[:, 0], np.floor((y + h) / c)], 1)),
            Diagnosis("your columns look flipped: column 0 is the left edge, y = +half_width_m (y points left).",
                      variant=np.stack([want[:, 0], int(round(2 * h / c)) - 1 - want[:, 1]], 1)),
            Diagnosis("astype(int) rounds towards zero, so points just beyond the far or left edge land in "
                      "row/column 0 instead of -1: round down with np.floor first.",
                      variant=np.stack([np.trunc((a - x) / c), np.trunc((h - y) / c)], 1)),
            Diagnosis("you rounded to the nearest cell: a cell covers [edge, edge + cell_m), so round down (np.floor).",
                      variant=np.stack([np.round((a - x) / c), np.round((h - y) / c)], 1)),
            Diagnosis("did you forget to divide by cell_m? Cells are cell_m metres wide.",
                      variant=np.stack([np.floor(a - x), np.floor(h - y)], 1)),
            Diagnosis("keep every point, even those outside the grid: the next task drops them.",
                      predicate=lambda g: g.ndim == 2 and g.shape[1] == 2 and g.shape[0] < len(pts)),
        ]
        expect_array(got, want, what, atol=0, dtype="i", axes=("point", "[row, col] entry"), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
@lesson.exercise(
    "bev_counts", task=2,
    hints=[
        "Use your point_cells, then keep only the points with 0 <= row < H and 0 <= col < W, where "
        "H = round((ahead_m) / cell_m) and W = round(2 * half_width_m / cell_m).",
        "Channel 0 counts points with z <= split_height_m (the road), channel 1 those with z > split_height_m.",
        "np.add.at(counts, (channel, rows, cols), 1) adds one per point, even when several points share a cell "
        "(counts[channel, rows, cols] += 1 would count a shared cell only once).",
    ],
    success="You have the raw 3D histogram: the below channel sees the road surface and kerbs, the above "
            "channel sees cars, pedestrians, poles and walls - the geometry a camera cannot measure.",
    reference=bev.bev_counts,
)
def _check_bev_counts(fn):
    split = SPLIT_M
    for seed, grid in ((2, DEFAULT_GRID), (3, ODD_GRID)):
        pts = _cloud(seed, 4000, grid)
        want = bev.bev_counts(pts, bev.BevGrid(**grid), split)
        what = (f"bev_counts(points, ahead_m={grid['ahead_m']}, half_width_m={grid['half_width_m']}, "
                f"cell_m={grid['cell_m']}, split_height_m={split})")
        H, W = want.shape[1:]
        with crash_diagnoses((r"IndexError: index -?\d+ is out of bounds",
                              "points outside the grid must be dropped before counting: keep the points with "
                              "0 <= row < H and 0 <= col < W (the check's cloud reaches beyond the grid).")):
            got = call(fn, pts, what=what, split_height_m=split, **grid)
        diagnoses = [
            Diagnosis("the two channels are swapped: channel 0 is below the split (z <= split), channel 1 above.",
                      variant=want[::-1]),
            Diagnosis("the grid is 2 * half_width_m wide (y runs from +half_width_m to -half_width_m): "
                      "W = round(2 * half_width_m / cell_m).",
                      predicate=lambda g, s=(2, H, W // 2): tuple(g.shape) == s),
            Diagnosis("point_cells was called without the grid: pass ahead_m, half_width_m and cell_m on, "
                      "point_cells(points, ahead_m, half_width_m, cell_m) (this case is not the default grid).",
                      variant=_counts_with(pts, grid, split, cells_grid=DEFAULT_GRID) if grid != DEFAULT_GRID
                      else None),
            Diagnosis("points beyond the far or left edge have NEGATIVE rows or columns, which numpy counts from "
                      "the end of the axis: keep 0 <= row and 0 <= col as well as row < H and col < W.",
                      variant=_counts_with(pts, grid, split, negative_wraps=True)),
            Diagnosis("rows and columns are transposed: the shape is (2, H, W) with H rows along x (forward) and "
                      "W columns along y.", variant=want.transpose(0, 2, 1)),
            Diagnosis("your rows look flipped: row 0 must be the far edge, the last row at the ego.",
                      variant=want[:, ::-1, :]),
            Diagnosis("your columns look flipped: column 0 is the left edge (y = +half_width_m).",
                      variant=want[:, :, ::-1]),
            Diagnosis("a point exactly at the split height belongs below it: below is z <= split_height_m.",
                      variant=_counts_with(pts, grid, split, split_inclusive_above=True)),
            Diagnosis("points outside the grid must be dropped, not piled onto the border cells (np.clip?).",
                      variant=_counts_with(pts, grid, split, clamp_outside=True)),
            Diagnosis("a cell shared by several points was counted once: use np.add.at (or np.bincount), "
                      "not counts[c, r, k] += 1.", predicate=lambda g: g.shape == want.shape
                      and np.array_equal(np.asarray(g) > 0, want > 0) and np.asarray(g).max() <= 1 < want.max()),
        ]
        expect_array(got, want, what, atol=0, axes=("channel", "row", "column"), diagnoses=diagnoses)
        # Invariant: a histogram does not care about the order of the points.
        perm = np.random.default_rng(seed).permutation(len(pts))
        again = call(fn, pts[perm], what=what + " on shuffled points", split_height_m=split, **grid)
        expect(np.array_equal(np.asarray(again), np.asarray(got)), "wrong_values",
               f"{what} changes when the points are shuffled; a histogram must not depend on the order of the points.")


# ---------------------------------------------------------------- task 3
@lesson.exercise(
    "bev_histogram", task=3,
    hints=[
        "Start from bev_counts, then below = min(count_below, clip) / clip and above = min(count_above, clip) / clip.",
        "The third channel is below + above (each already clipped and normalised), so it lies in [0, 2].",
        "np.stack([below, above, below + above]).astype(np.float32) gives the (3, H, W) float32 image.",
    ],
    success="This is the paper's LiDAR input I_lidar: a 3-channel image a ResNet can read like a photo, with "
            "saturated counts so a wall of a thousand returns does not drown a pedestrian's ten.",
    reference=bev.bev_histogram,
)
def _check_bev_histogram(fn):
    split = SPLIT_M
    for seed, grid, clip in ((4, DEFAULT_GRID, 5.0), (5, ODD_GRID, 3.0)):
        pts = _dense_cloud(seed, grid)
        want = bev.bev_histogram(pts, split_height_m=split, clip=clip, **grid)
        counts = bev.bev_counts(pts, bev.BevGrid(**grid), split).astype(np.float64)
        what = (f"bev_histogram(points, ahead_m={grid['ahead_m']}, half_width_m={grid['half_width_m']}, "
                f"cell_m={grid['cell_m']}, split_height_m={split}, clip={clip})")
        got = call(fn, pts, what=what, split_height_m=split, clip=clip, **grid)
        clipped = np.minimum(counts, clip)
        H, W = want.shape[1:]
        diagnoses = [
            Diagnosis("the grid was not passed on to bev_counts: call bev_counts(points, ahead_m, half_width_m, "
                      "cell_m, split_height_m) with every argument (this case is not the default grid).",
                      predicate=lambda g, s=(3, H, W): tuple(g.shape) != s and tuple(g.shape) == (3, *bev.BevGrid(
                          **DEFAULT_GRID).shape)),
            Diagnosis(f"split_height_m was not passed on to bev_counts, so it split at its default 0.2 m: this "
                      f"case splits at {split:g} m; pass every argument on.",
                      variant=bev.bev_histogram(pts, split_height_m=0.2, clip=clip, **grid)),
            Diagnosis(f"use the `clip` argument (this case passes clip={clip:g}), not a fixed number.",
                      variant=bev.bev_histogram(pts, split_height_m=split, clip=5.0, **grid) if clip != 5.0
                      else None),
            Diagnosis("values exceed 1 in the below/above channels: did you forget to clip the counts at `clip` "
                      "before dividing?", variant=np.concatenate([counts / clip, counts.sum(0, keepdims=True) / clip])),
            Diagnosis(f"values reach {clip:g}: did you forget to divide by the clip (normalise to [0, 1])?",
                      variant=np.concatenate([clipped, clipped.sum(0, keepdims=True)])),
            Diagnosis("the total channel is the sum of the two clipped, normalised channels (so it lies in [0, 2]), "
                      "not the clipped total count.",
                      variant=np.concatenate([clipped / clip, np.minimum(counts.sum(0, keepdims=True), clip) / clip])),
            Diagnosis("the histogram has three channels: [below, above, below + above]; the total channel is missing.",
                      variant=want[:2]),
            Diagnosis("your rows look flipped: row 0 must be the far edge, the last row at the ego.",
                      variant=want[:, ::-1, :]),
            Diagnosis("the below and above channels are swapped: channel 0 is z <= split_height_m.",
                      variant=want[[1, 0, 2]]),
            Diagnosis("rows and columns are transposed: (3, H, W) with H rows along x (forward).",
                      variant=want.transpose(0, 2, 1)),
            Diagnosis("values exceed 1 in the below/above channels: clip the counts at `clip` before dividing.",
                      predicate=lambda g: np.asarray(g)[:2].max() > 1.0 + 1e-6),
        ]
        # Tolerance: float32 division, one ulp or so.
        expect_array(got, want, what, atol=1e-6, dtype="f", axes=("channel", "row", "column"), diagnoses=diagnoses)
        expect(got.dtype == np.float32, "wrong_dtype",
               f"{what} should be float32 (the model's input dtype), got {got.dtype}: end with .astype(np.float32).")
