"""Safe distances along the predicted path (paper appendix, "s_1', s_2'"; docs/DESIGN.md section 6).

s_t' is how far the ego footprint can move along the predicted waypoint path before it
overlaps an object forecast for time t (t = 0.5 s for s1', t = 1 s for s2'). The sweep:

1. the path is the polyline ego origin -> waypoints (ego frame, x forward, y left [m]);
2. it is sampled every `step_m` (0.25 m) of arc length from 0 to its end;
3. at each sample the ego box (length x width, centred on the sample, oriented along the
   path segment) is tested against every forecast box with the separating axis theorem,
   all (sample, object) pairs at once (after a cheap bounding-circle reject);
4. s' = arc length of the last sample before the first overlap; 0 if the ego already
   overlaps; the whole path length if nothing blocks it.

Then s_t = max(s_t' - s_bar, 0): s_bar [m] is the paper's extra margin.
"""
from __future__ import annotations

import numpy as np

# The default ego footprint, when the caller has no better number, is the simulated ego's.
from interfuser_lite.world.vehicle import EGO_LENGTH_M, EGO_WIDTH_M  # noqa: F401 (re-exported)

STEP_M = 0.25          # [m] arc-length spacing of the sweep
S_BAR_M = 2.0          # [m] paper appendix: augmented distance for extra safety (safety_lp reads it)
SAFE_HORIZONS_S = (0.5, 1.0)   # [s] the forecasts s1' and s2' are swept against


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise overlap of oriented boxes (separating axis theorem, touching counts).

    a: (S, 5), b: (N, 5) [x, y, yaw, length, width]. Returns (S, N) bool.
    Two rectangles are separated iff one of their four edge normals separates them; along
    an axis u the boxes' half-projections are hl |u . u_box| + hw |u . v_box|, so each test
    is elementwise on (S, N) arrays (no corners needed).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 5)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 5)
    ya, yb = a[:, None, 2], b[None, :, 2]
    hla, hwa = 0.5 * a[:, None, 3], 0.5 * a[:, None, 4]
    hlb, hwb = 0.5 * b[None, :, 3], 0.5 * b[None, :, 4]
    dx, dy = b[None, :, 0] - a[:, None, 0], b[None, :, 1] - a[:, None, 1]  # (S, N) centre offsets
    ca, sa, cb, sb = np.cos(ya), np.sin(ya), np.cos(yb), np.sin(yb)
    c = np.abs(ca * cb + sa * sb)  # |cos(yb - ya)|
    s = np.abs(sa * cb - ca * sb)  # |sin(yb - ya)|
    return (
        (np.abs(dx * ca + dy * sa) <= hla + hlb * c + hwb * s)      # axis u_a (a's heading)
        & (np.abs(-dx * sa + dy * ca) <= hwa + hlb * s + hwb * c)   # axis v_a
        & (np.abs(dx * cb + dy * sb) <= hlb + hla * c + hwa * s)    # axis u_b
        & (np.abs(-dx * sb + dy * cb) <= hwb + hla * s + hwa * c)   # axis v_b
    )


def sample_path(waypoints_ego: np.ndarray, step_m: float = STEP_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the polyline origin -> waypoints every step_m of arc length.

    waypoints_ego: (L, 2) [m] ego frame. Returns (arc (S,) [m], xy (S, 2) [m], yaw (S,) [rad]);
    the yaw of a sample is the direction of the segment it lies on.
    """
    wp = np.asarray(waypoints_ego, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != 2 or not np.isfinite(wp).all():
        raise ValueError(f"waypoints must be a finite (L, 2) array in the ego frame, got shape {wp.shape}")
    pts = np.concatenate([np.zeros((1, 2)), wp], axis=0)
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-6  # repeated points give no direction
    if not keep.any():
        return np.zeros(1), np.zeros((1, 2)), np.zeros(1)
    seg, seg_len = seg[keep], seg_len[keep]
    starts = np.concatenate([np.zeros((1, 2)), np.cumsum(seg, axis=0)[:-1]], axis=0)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    arc = np.arange(0.0, cum[-1] + 1e-9, step_m)
    k = np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(seg) - 1)
    xy = starts[k] + seg[k] * ((arc - cum[k]) / seg_len[k])[:, None]
    yaw = np.arctan2(seg[k, 1], seg[k, 0])
    return arc, xy, yaw


def free_distances(
    waypoints_ego: np.ndarray,
    box_sets: list[np.ndarray],
    ego_length: float = EGO_LENGTH_M,
    ego_width: float = EGO_WIDTH_M,
    step_m: float = STEP_M,
) -> list[float]:
    """For each set of boxes (N_k, 5) [x, y, yaw, length, width] (ego frame, full extents):
    how far [m] the ego footprint moves along the path before it overlaps any of them.

    One sweep: the path is sampled once and all sets are tested together.
    """
    arc, xy, yaw = sample_path(waypoints_ego, step_m)
    sets = [np.asarray(b, dtype=np.float64).reshape(-1, 5) for b in box_sets]
    out = [float(arc[-1])] * len(sets)
    boxes = np.concatenate(sets, axis=0) if sets else np.zeros((0, 5))
    if boxes.shape[0] == 0:
        return out
    owner = np.repeat(np.arange(len(sets)), [len(b) for b in sets])
    # Cheap reject: boxes whose bounding circle never comes near the swept path.
    reach = 0.5 * np.hypot(ego_length, ego_width) + 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
    near = (np.linalg.norm(boxes[None, :, :2] - xy[:, None, :], axis=-1) <= reach).any(axis=0)
    if not near.any():
        return out
    boxes, owner = boxes[near], owner[near]
    ego = np.column_stack([xy, yaw, np.full_like(yaw, ego_length), np.full_like(yaw, ego_width)])
    hit = boxes_overlap(ego, boxes)  # (S, N)
    for k in np.unique(owner):
        blocked = hit[:, owner == k].any(axis=1)
        if blocked.any():
            first = int(np.argmax(blocked))
            out[k] = 0.0 if first == 0 else float(arc[first - 1])
    return out


def free_distance(
    waypoints_ego: np.ndarray,
    boxes_ego: np.ndarray,
    ego_length: float = EGO_LENGTH_M,
    ego_width: float = EGO_WIDTH_M,
    step_m: float = STEP_M,
) -> float:
    """How far [m] the ego footprint moves along the path before it overlaps any box.

    boxes_ego: (N, 5) [x, y, yaw, length, width], ego frame (full extents).
    """
    return free_distances(waypoints_ego, [boxes_ego], ego_length, ego_width, step_m)[0]


def safe_distances(
    waypoints_ego: np.ndarray,
    forecasts,
    ego_length: float = EGO_LENGTH_M,
    ego_width: float = EGO_WIDTH_M,
    step_m: float = STEP_M,
) -> tuple[float, float]:
    """(s1', s2') [m]: free distance along the path against the boxes forecast for 0.5 s and 1 s.

    forecasts: a `tracker.Forecast` in the ego frame (uses its 0.5 s and 1 s boxes), or a
    pair (boxes_t1, boxes_t2) of (N, 5) arrays in the ego frame.
    """
    if hasattr(forecasts, "at"):
        b1, b2 = (forecasts.at(h) for h in SAFE_HORIZONS_S)
    else:
        b1, b2 = forecasts
    s1, s2 = free_distances(waypoints_ego, [b1, b2], ego_length, ego_width, step_m)
    return s1, s2


def apply_margin(s_prime: float | np.ndarray, s_bar: float = S_BAR_M):
    """s_t = max(s_t' - s_bar, 0) (paper appendix)."""
    return np.maximum(np.asarray(s_prime, dtype=np.float64) - s_bar, 0.0)
