"""Checks for lesson 07, decoding the object density map (reference: `interfuser_lite.driving.decode`).

    from interfuser_lite.checks.lesson07 import check, hint, solution
    check.local_maxima(local_maxima)
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.checks._core import Diagnosis, Lesson, call, expect, expect_array
from interfuser_lite.driving import decode

lesson = Lesson(7)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

NEIGHBOURS_8 = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]
NEIGHBOURS_4 = [(-1, 0), (0, -1), (0, 1), (1, 0)]


def _quantised_map(seed: int, shape: tuple[int, int], step: float = 0.1) -> np.ndarray:
    """A seeded probability map rounded to `step`, so equal neighbours (ties) are common and
    values land exactly on the thresholds 0.5 and 0.9."""
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(0, 1, shape) / step) * step


def _plateau_map() -> np.ndarray:
    """Hand-made ties: equal pairs side by side, one above the other, diagonal, and on the edges."""
    p = np.zeros((9, 12))
    p[2, 2] = p[2, 3] = 0.8          # side by side: only (2, 2) is the maximum
    p[5, 1] = p[6, 1] = 0.7          # one above the other: only (5, 1)
    p[3, 7] = p[4, 8] = 0.6          # diagonal: only (3, 7)
    p[7, 9] = p[6, 10] = 0.65        # anti-diagonal: only (6, 10), the first in raster order
    p[0, 11] = 0.9                   # a corner cell: the grid's outside counts as -inf
    p[8, 0] = 0.55                   # the opposite corner (np.roll would compare it with p[0, 11])
    p[0, 5] = 0.3
    p[8, 5] = 0.4                    # top and bottom edges of one column
    return p


def _maxima_with(prob: np.ndarray, neighbours, strict_before: bool = True, strict_after: bool = False,
                 wrap: bool = False, outside: float = -np.inf) -> np.ndarray:
    """Local maxima as a known variant computes them (for diagnoses only)."""
    H, W = prob.shape
    out = np.ones((H, W), dtype=bool)
    for di, dj in neighbours:
        if wrap:
            nb = np.roll(prob, (-di, -dj), axis=(0, 1))
        else:
            padded = np.full((H + 2, W + 2), outside)
            padded[1:-1, 1:-1] = prob
            nb = padded[1 + di:1 + di + H, 1 + dj:1 + dj + W]
        earlier = di < 0 or (di == 0 and dj < 0)
        strict = strict_before if earlier else strict_after
        out &= (prob > nb) if strict else (prob >= nb)
    return out


# ---------------------------------------------------------------- task 1
@lesson.exercise(
    "local_maxima", task=1,
    hints=[
        "Pad the map with -inf on every side (np.full((H + 2, W + 2), -np.inf), then copy prob into the middle): "
        "the neighbour at offset (di, dj) of every cell is then the slice "
        "padded[1 + di : 1 + di + H, 1 + dj : 1 + dj + W].",
        "Loop over the 8 offsets (di, dj) in {-1, 0, 1}^2 except (0, 0), and AND together one comparison per offset.",
        "The tie rule: compare with `>` for the neighbours before the cell in raster order (di < 0, or di == 0 and "
        "dj < 0) and with `>=` for the ones after it, so of two equal neighbours only the first is a maximum.",
    ],
    success="A blurred blob of probability now gives one object at its peak instead of a cluster of cells, and "
            "two equal cells give one object, not zero or two.",
    reference=decode.local_maxima,
)
def _check_local_maxima(fn):
    cases = [("a 20 x 20 map rounded to 0.1 (many ties)", _quantised_map(0, (20, 20))),
             ("a 7 x 11 map rounded to 0.2", _quantised_map(1, (7, 11), 0.2)),
             ("hand-made plateaus and corner peaks (9 x 12)", _plateau_map()),
             ("a smooth 20 x 20 map without ties", np.random.default_rng(2).uniform(0, 1, (20, 20)))]
    for name, prob in cases:
        want = decode.local_maxima(prob)
        what = f"local_maxima(prob) on {name}"
        got = call(fn, prob, what=what)
        diagnoses = [
            Diagnosis("you compare 4 neighbours (up, down, left, right); the 3x3 neighbourhood of the paper's "
                      "surrounding grids has 8: "
                      "include the diagonals.", variant=_maxima_with(prob, NEIGHBOURS_4)),
            Diagnosis("two equal neighbours are BOTH maxima in your answer, so one object becomes two: break the tie "
                      "with `>` against the neighbours before the cell in raster order.",
                      variant=_maxima_with(prob, NEIGHBOURS_8, strict_before=False, strict_after=False)),
            Diagnosis("two equal neighbours are NEITHER a maximum in your answer, so a flat-topped object vanishes: "
                      "use `>=` against the neighbours after the cell in raster order.",
                      variant=_maxima_with(prob, NEIGHBOURS_8, strict_before=True, strict_after=True)),
            Diagnosis("your tie rule keeps the LAST of two equal neighbours; the rule is the first in raster order "
                      "(`>` against the cells before, `>=` against the cells after).",
                      variant=_maxima_with(prob, NEIGHBOURS_8, strict_before=False, strict_after=True)),
            Diagnosis("the map wraps around at its edges (np.roll?): a cell on the top edge is compared with the "
                      "bottom row. Outside the map there is nothing: pad with -inf instead.",
                      variant=_maxima_with(prob, NEIGHBOURS_8, wrap=True)),
            Diagnosis("one of the 8 neighbours is never compared (the public InterFuser code has this bug: it checks "
                      "7). Loop over all 8 offsets.",
                      predicate=lambda g: any(np.array_equal(np.asarray(g, bool), _maxima_with(
                          prob, [o for o in NEIGHBOURS_8 if o != skip])) for skip in NEIGHBOURS_8)),
            Diagnosis("a cell on the edge of the map loses to the outside: you padded with 0 (np.pad's default), so "
                      "an edge cell of probability 0 ties with the padding and is no maximum. Outside the map "
                      "there is nothing: pad with -inf (np.pad(prob, 1, constant_values=-np.inf)).",
                      variant=_maxima_with(prob, NEIGHBOURS_8, outside=0.0)),
        ]
        expect_array(got, want, what, atol=0, dtype="b", axes=("row", "column"), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
def _threshold_maps() -> list[tuple[str, np.ndarray]]:
    """Maps with cells exactly at 0.5 and 0.9, below/above them, maxima and non-maxima."""
    crafted = np.zeros((20, 20))
    crafted[2, 2], crafted[2, 3] = 0.9, 0.95      # 0.9 exactly, not a maximum: no criterion fires
    crafted[6, 6] = 0.5                            # an isolated maximum exactly at threshold2: not an object
    crafted[10, 10], crafted[10, 11] = 0.92, 0.97  # two confident cells side by side: criterion 1 fires twice
    crafted[15, 4], crafted[14, 4] = 0.6, 0.7      # a blob under 0.9: only its peak (14, 4)
    crafted[18, 16] = 0.45                         # a maximum below threshold2
    return [("a crafted 20 x 20 map (values at, above and below both thresholds)", crafted),
            ("a seeded 20 x 20 map rounded to 0.05", _quantised_map(3, (20, 20), 0.05)),
            ("a seeded 20 x 20 map rounded to 0.05", _quantised_map(4, (20, 20), 0.05))]


@lesson.exercise(
    "object_cells", task=2,
    hints=[
        "Criterion 1 is `prob > threshold1`; criterion 2 is `(prob > threshold2) & is_max` with is_max from your "
        "local_maxima (or decode.local_maxima).",
        "A cell holds an object when EITHER criterion holds: combine them with `|`, not `&`.",
        "Both comparisons are strict (`>`): a cell exactly at a threshold does not pass it.",
    ],
    success="This is the paper's rule: confident cells are kept as they are, and a weaker blob still yields its "
            "peak - recall for faint objects without a cloud of duplicates around each one.",
    reference=lambda prob, threshold1=0.9, threshold2=0.5: (prob > threshold1)
    | ((prob > threshold2) & decode.local_maxima(prob)),
)
def _check_object_cells(fn):
    for name, prob in _threshold_maps():
        for t1, t2 in ((decode.THRESHOLD1, decode.THRESHOLD2), (0.8, 0.3)):
            is_max = decode.local_maxima(prob)
            want = (prob > t1) | ((prob > t2) & is_max)
            what = f"object_cells(prob, threshold1={t1}, threshold2={t2}) on {name}"
            got = call(fn, prob, t1, t2, what=what)
            diagnoses = [
                Diagnosis("you joined the two criteria with AND; a cell holds an object when EITHER holds (`|`).",
                          variant=(prob > t1) & (prob > t2) & is_max),
                Diagnosis("a cell exactly at a threshold passes in your answer; the comparisons are strict (`>`).",
                          variant=(prob >= t1) | ((prob >= t2) & is_max)),
                Diagnosis("a cell exactly at threshold1 passes in your answer; criterion 1 is strict, "
                          "prob > threshold1.",
                          variant=(prob >= t1) | ((prob > t2) & is_max)),
                Diagnosis("a local maximum exactly at threshold2 passes in your answer; criterion 2 is strict, "
                          "prob > threshold2.", variant=(prob > t1) | ((prob >= t2) & is_max)),
                Diagnosis("you keep every cell above threshold2: criterion 2 needs the cell to be a local maximum "
                          "as well, and threshold1 (the higher one) is the one for any cell "
                          "(are the thresholds swapped?).",
                          variant=(prob > t1) | (prob > t2)),
                Diagnosis("criterion 1 is missing: a cell above threshold1 is an object even when a neighbour is "
                          "higher.", variant=(prob > t2) & is_max),
                Diagnosis("criterion 2 has lost its threshold: every local maximum passes in your answer, even one "
                          "of probability 0. Criterion 2 is (prob > threshold2) & is_max.",
                          variant=(prob > t1) | is_max),
                Diagnosis("criterion 2 is missing: only cells above threshold1 pass in your answer, so a soft blob "
                          "below it yields no object. Add (prob > threshold2) & is_max with `|`.",
                          variant=prob > t1),
                Diagnosis(f"your answer uses the default thresholds 0.9 and 0.5, not the ones passed in "
                          f"(threshold1={t1}, threshold2={t2}): compare with the arguments.",
                          variant=(prob > decode.THRESHOLD1) | ((prob > decode.THRESHOLD2) & is_max)),
            ]
            expect_array(got, want, what, atol=0, dtype="b", axes=("row", "column"), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 3
def _box_map(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A seeded SI density map with n object cells (cars, bicycles, pedestrians) and their (rows, cols)
    in raster order; some half-extents negative, as an undertrained model outputs them."""
    rng = np.random.default_rng(seed)
    m = np.zeros((20, 20, 7))
    flat = np.sort(rng.choice(400, n, replace=False))
    rows, cols = np.divmod(flat, 20)
    kind = rng.integers(0, 3, n)                             # 0 car, 1 bicycle, 2 pedestrian
    hl = np.choose(kind, [rng.uniform(2.0, 2.8, n), rng.uniform(0.8, 1.0, n), rng.uniform(0.2, 0.35, n)])
    hw = np.choose(kind, [rng.uniform(0.85, 1.1, n), rng.uniform(0.25, 0.35, n), rng.uniform(0.2, 0.3, n)])
    sign = np.where(rng.uniform(size=n) < 0.15, -1.0, 1.0)
    m[rows, cols] = np.stack([np.full(n, 1.0), rng.uniform(-0.9, 0.9, n), rng.uniform(-0.9, 0.9, n),
                              rng.uniform(-np.pi, np.pi, n), sign * hl, hw, rng.uniform(0, 8, n)], axis=1)
    return m, rows, cols


def _boxes_with(m, rows, cols, *, swap_offsets=False, heading_sign=1.0, y_right=False, enlarge=True,
                enlarge_all=False, half=False, rows_cols_swapped=False, no_abs=False, heading_scale=1.0,
                no_offsets=False) -> np.ndarray:
    """Boxes as a known variant computes them (for diagnoses only)."""
    cells = m[rows, cols]
    r, c = (cols, rows) if rows_cols_swapped else (rows, cols)
    x0 = decode.ROW0_X_M - r * decode.CELL_M
    y0 = (c * decode.CELL_M - decode.COL0_Y_M) if y_right else (decode.COL0_Y_M - c * decode.CELL_M)
    ox, oy = (cells[:, 2], cells[:, 1]) if swap_offsets else (cells[:, 1], cells[:, 2])
    if no_offsets:
        ox, oy = 0.0 * ox, 0.0 * oy
    hl = cells[:, 4] if no_abs else np.abs(cells[:, 4])
    hw = cells[:, 5] if no_abs else np.abs(cells[:, 5])
    small = decode.classify(np.abs(cells[:, 4]), np.abs(cells[:, 5])) != decode.KIND_VEHICLE
    scale = np.where(small | enlarge_all, decode.SMALL_ENLARGE, 1.0) if enlarge else 1.0
    k = 1.0 if half else 2.0
    heading = heading_sign * heading_scale * cells[:, 3]
    return np.stack([x0 + ox, y0 + oy, heading, k * hl * scale, k * hw * scale], axis=1)


def _half_cell_off(got: np.ndarray, want: np.ndarray) -> bool:
    """Whether x or y (or both) are off by exactly half a cell everywhere, the rest right."""
    dx, dy = got[:, 0] - want[:, 0], got[:, 1] - want[:, 1]
    shifts = {0.0, 0.5, -0.5}
    off = [next((d for d in shifts if np.allclose(v, d, atol=1e-6)), None) for v in (dx, dy)]
    return (None not in off and off != [0.0, 0.0]
            and np.allclose(got[:, 2:], want[:, 2:], atol=1e-6))


@lesson.exercise(
    "cell_boxes", task=3,
    hints=[
        "Cell (i, j) has its centre at x = 17.5 - i (forward) and y = 9.5 - j (left: column 0 is the LEFT edge); "
        "add offset_x (channel 1) to x and offset_y (channel 2) to y.",
        "Channel 3 is the heading relative to the ego, already in radians: copy it. Channels 4 and 5 are HALF the "
        "length and width: double them, after np.abs (an untrained model can output a negative extent).",
        "Small objects: full width 2|hw| < 1.2 m (decode.SMALL_WIDTH_M) is a pedestrian or a bicycle; multiply its "
        "length and width by 2 (decode.SMALL_ENLARGE). Cars keep their size.",
    ],
    success="Each object cell is now a box in metres in the ego frame - exactly what the tracker and the safety "
            "controller consume - with pedestrians and cyclists given twice the room, as the paper asks for safety.",
    reference=lambda density_si, rows, cols: _boxes_with(density_si, rows, cols),
)
def _check_cell_boxes(fn):
    for seed, n in ((5, 40), (6, 25)):
        m, rows, cols = _box_map(seed, n)
        det = decode.decode_density(m)   # every chosen cell has prob 1 > threshold1: decoded, in raster order
        want = det.boxes()
        expect(len(det) == n, "crashed", "internal error: the check's map did not decode as built")
        what = f"cell_boxes(density_si, rows, cols) on a seeded map with {n} objects"
        got = call(fn, m, rows, cols, what=what)
        diagnoses = [
            Diagnosis("the offsets are added to the wrong axes: channel 1 (offset_x) is forward and goes to x, "
                      "channel 2 (offset_y) is left and goes to y.",
                      variant=_boxes_with(m, rows, cols, swap_offsets=True)),
            Diagnosis("the heading has the wrong sign: channel 3 is already the heading relative to the ego "
                      "(counter-clockwise positive); copy it as it is.",
                      variant=_boxes_with(m, rows, cols, heading_sign=-1)),
            Diagnosis("your y points right: column j has its centre 9.5 - j m to the LEFT (y = 9.5 - j), since "
                      "column 0 is the left edge.", variant=_boxes_with(m, rows, cols, y_right=True)),
            Diagnosis("rows and columns are swapped: the row gives x (forward, 17.5 - i), the column gives y.",
                      variant=_boxes_with(m, rows, cols, rows_cols_swapped=True)),
            Diagnosis("channels 4 and 5 are HALF the length and width: the box wants the full extents (x 2).",
                      variant=_boxes_with(m, rows, cols, half=True)),
            Diagnosis("pedestrians and bicycles (full width < 1.2 m) must be enlarged x2 for safety; yours keep "
                      "their decoded size.", variant=_boxes_with(m, rows, cols, enlarge=False)),
            Diagnosis("only small objects (full width < 1.2 m) are enlarged; your cars are enlarged too (compare "
                      "the FULL width 2 |half_width| with 1.2 m, not the half width).",
                      variant=_boxes_with(m, rows, cols, enlarge_all=True)),
            Diagnosis("some of your lengths are negative: take np.abs of the half-extents first (an undertrained "
                      "model can output a negative one).", predicate=lambda g: np.asarray(g)[:, 3:].min() < 0),
            Diagnosis("the heading is already in radians (channel 3): you converted it as if it were degrees.",
                      variant=_boxes_with(m, rows, cols, heading_scale=np.pi / 180)),
            Diagnosis("the heading is already in radians (channel 3): you converted it to degrees.",
                      variant=_boxes_with(m, rows, cols, heading_scale=180 / np.pi)),
            Diagnosis("your positions are the cell centres: add the offsets (channels 1 and 2) - they place the "
                      "object inside its cell.", variant=_boxes_with(m, rows, cols, no_offsets=True)),
            Diagnosis("your positions are half a cell (0.5 m) off: cell (i, j) has its CENTRE at x = 17.5 - i, "
                      "y = 9.5 - j (row 0 spans 18 to 17 m ahead), not its edge.",
                      predicate=lambda g: _half_cell_off(np.asarray(g, float), want)),
        ]
        expect_array(got, want, what, atol=1e-5, dtype="f", axes=("object", "field"), diagnoses=diagnoses)
