"""Object density map -> objects (paper Section 3.3, the two criteria; docs/DESIGN.md section 6).

The density map M is (R, R, 7) = (20, 20, 7) in SI units (see `labels.py`; the model's
normalised output goes through `labels.denormalize_density` first). Grid, ego frame
(origin at the ego centre on the ground, x forward, y left; docs/DESIGN.md section 2):

    row i    has its centre  x = 17.5 - i  m ahead   (row 0 is the far edge)
    column j has its centre  y = 9.5 - j   m (left)  (column 0 is the left edge,
                                                      i.e. j - 9.5 m to the right)

Channels: [prob, offset_x (fwd, m), offset_y (left, m), heading (rad, rel. ego),
half_length (m), half_width (m), speed (m/s)].

A cell holds an object when either criterion holds:
  1. prob > threshold1 (0.9);
  2. prob > threshold2 (0.5) and the cell is the maximum of its 3x3 neighbourhood,
     all 8 neighbours (the reference implementation compares against 7 by mistake).
     Tie rule: among equal neighbours the first in raster order (smaller row, then
     smaller column) is the maximum, so a plateau of two equal cells is one object.
     Cells outside the map count as -inf, so an edge cell can be a maximum.

Pedestrians and bicycles are told apart from cars by their extents and are enlarged x2
(the paper's "augment the shape of objects" for safety).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from interfuser_lite.labels import CELL_M, GRID_AHEAD_M, GRID_HALF_WIDTH_M, GRID_SIZE, cell_centres

# The density grid is the labels' (labels.py owns it); named here as decoding reads it.
GRID_R = GRID_SIZE                          # cells per side
ROW0_X_M = GRID_AHEAD_M - 0.5 * CELL_M      # [m] x of row 0's centre (ego frame, forward): 17.5
COL0_Y_M = GRID_HALF_WIDTH_M - 0.5 * CELL_M  # [m] y of column 0's centre (ego frame, left): 9.5
THRESHOLD1 = 0.9            # criterion 1: a confident cell
THRESHOLD2 = 0.5            # criterion 2: a local maximum above this

# Size classes from the full footprint [m]; minitown's actors are pedestrians about
# 0.5 x 0.5 m, bicycles about 1.8 x 0.6 m, cars 4.5 x 1.9 m, trucks longer and wider.
SMALL_WIDTH_M = 1.2         # full width below this: pedestrian or bicycle
PEDESTRIAN_LENGTH_M = 1.0   # small and shorter than this: pedestrian, else bicycle
SMALL_ENLARGE = 2.0         # extents multiplier for pedestrians and bicycles (safety)

KIND_VEHICLE, KIND_BICYCLE, KIND_PEDESTRIAN = 0, 1, 2
KIND_NAMES = ("vehicle", "bicycle", "pedestrian")
MERGE_RADIUS_M = 1.0        # [m] detections this near a likelier one are one object (`decode_density(merge_m=...)`:
                            # what the safety controller and the "_merged" validation metrics use)


@dataclass
class Detections:
    """N decoded objects, ego frame. Every field is an (N,) array.

    half_length, half_width are the safety extents (pedestrians and bicycles x2);
    raw_half_length, raw_half_width the decoded ones.
    """

    x: np.ndarray            # [m] forward
    y: np.ndarray            # [m] left
    heading: np.ndarray      # [rad] relative to the ego's heading
    half_length: np.ndarray  # [m] safety extent (enlarged for small objects)
    half_width: np.ndarray   # [m]
    speed: np.ndarray        # [m/s] along the heading
    prob: np.ndarray         # existence probability of the cell
    kind: np.ndarray         # int: KIND_VEHICLE / KIND_BICYCLE / KIND_PEDESTRIAN
    row: np.ndarray          # int: cell it was decoded from
    col: np.ndarray
    raw_half_length: np.ndarray = field(default_factory=lambda: np.zeros(0))
    raw_half_width: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def xy(self) -> np.ndarray:
        """(N, 2) [m] ego frame."""
        return np.stack([self.x, self.y], axis=-1)

    def boxes(self) -> np.ndarray:
        """(N, 5) [x, y, heading, length, width] with full safety extents [m], ego frame."""
        return np.stack([self.x, self.y, self.heading, 2 * self.half_length, 2 * self.half_width], axis=-1)

    @staticmethod
    def empty() -> "Detections":
        z, zi = np.zeros(0), np.zeros(0, dtype=np.int64)
        return Detections(z, z, z, z, z, z, z, zi, zi, zi, z, z)


def classify(half_length: np.ndarray, half_width: np.ndarray) -> np.ndarray:
    """Kind of each object from its half-extents [m] (thresholds above). Returns (N,) int."""
    small = 2 * np.asarray(half_width) < SMALL_WIDTH_M
    short = 2 * np.asarray(half_length) < PEDESTRIAN_LENGTH_M
    return np.where(small, np.where(short, KIND_PEDESTRIAN, KIND_BICYCLE), KIND_VEHICLE).astype(np.int64)


def local_maxima(prob: np.ndarray) -> np.ndarray:
    """(R, R) bool: the cell is the maximum of its 3x3 neighbourhood (all 8 neighbours).

    Tie rule: a cell must be strictly greater than the neighbours before it in raster
    order (the row above, and the cell to its left) and at least equal to the ones
    after it; so of equal neighbours only the first in raster order is a maximum.
    """
    H, W = prob.shape
    padded = np.full((H + 2, W + 2), -np.inf)
    padded[1:-1, 1:-1] = prob
    is_max = np.ones((H, W), dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            neighbour = padded[1 + di : 1 + di + H, 1 + dj : 1 + dj + W]
            earlier = di < 0 or (di == 0 and dj < 0)  # before the cell in raster order
            is_max &= (prob > neighbour) if earlier else (prob >= neighbour)
    return is_max


def decode_density(
    density_si: np.ndarray,
    threshold1: float = THRESHOLD1,
    threshold2: float = THRESHOLD2,
    enlarge_small: float = SMALL_ENLARGE,
    merge_m: float | None = None,
) -> Detections:
    """Decode a density map into objects (module docstring has the rule and frames).

    density_si: (20, 20, 7) SI units. threshold2 <= threshold1.
    merge_m: if given, detections whose centres lie within merge_m [m] of a more probable
        one are dropped (criterion 1 can fire in two cells of one object; the paper keeps
        both, so the default None keeps both too).
    Returns `Detections` in the ego frame, ordered by cell (raster order).
    """
    m = np.asarray(density_si, dtype=np.float64)
    if m.shape != (GRID_R, GRID_R, 7):
        raise ValueError(
            f"density map has shape {m.shape}, expected ({GRID_R}, {GRID_R}, 7) in SI units; "
            "a batch needs indexing ([0]) and the model's output needs labels.denormalize_density"
        )
    if not threshold2 <= threshold1:
        raise ValueError(f"threshold2 ({threshold2}) must not exceed threshold1 ({threshold1})")
    prob = m[..., 0]
    hit = (prob > threshold1) | ((prob > threshold2) & local_maxima(prob))
    rows, cols = np.nonzero(hit)  # raster order
    if rows.size == 0:
        return Detections.empty()
    centre = cell_centres()[rows, cols]  # (N, 2) [m] ego frame: the cells' centres (labels owns the grid)
    cells = m[rows, cols]  # (N, 7)
    x = centre[:, 0] + cells[:, 1]
    y = centre[:, 1] + cells[:, 2]
    raw_hl = np.abs(cells[:, 4])
    raw_hw = np.abs(cells[:, 5])
    kind = classify(raw_hl, raw_hw)
    scale = np.where(kind == KIND_VEHICLE, 1.0, enlarge_small)
    det = Detections(
        x=x, y=y, heading=cells[:, 3], half_length=raw_hl * scale, half_width=raw_hw * scale,
        speed=cells[:, 6], prob=prob[rows, cols], kind=kind, row=rows.astype(np.int64),
        col=cols.astype(np.int64), raw_half_length=raw_hl, raw_half_width=raw_hw,
    )
    if merge_m is not None and len(det) > 1:
        det = _merge(det, merge_m)
    return det


def _merge(det: Detections, radius_m: float) -> Detections:
    """Keep the most probable detection of each cluster of centres within radius_m."""
    order = np.argsort(-det.prob, kind="stable")
    xy = det.xy
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1)  # (N, N)
    keep: list[int] = []
    for k in order:
        if not keep or dist[k, keep].min() > radius_m:
            keep.append(int(k))
    idx = np.sort(np.array(keep))
    return select(det, idx)


def select(det: Detections, idx: np.ndarray) -> Detections:
    """The detections at indices idx."""
    return Detections(**{name: getattr(det, name)[idx] for name in det.__dataclass_fields__})
