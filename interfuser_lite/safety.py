"""Safe distances along the predicted path (paper appendix, "s_1', s_2'"; SPEC.md section 6).

s_t' is how far the ego footprint can move along the predicted waypoint path before it
overlaps an object forecast for time t (t = 0.5 s for s1', t = 1 s for s2'). The sweep:

1. the path is the polyline ego origin -> waypoints (ego frame, x forward, y left [m]);
2. it is sampled every `step_m` (0.25 m) of arc length from 0 to its end;
3. at each sample the ego box (length x width, centred on the sample, oriented along the
   path segment) is tested against every forecast box with the separating axis theorem,
   all (sample, object) pairs at once;
4. s' = arc length of the last sample before the first overlap; 0 if the ego already
   overlaps; the whole path length if nothing blocks it.

Then s_t = max(s_t' - s_bar, 0): s_bar [m] is the paper's extra margin.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

STEP_M = 0.25          # [m] arc-length spacing of the sweep
EGO_LENGTH_M = 4.5     # [m] default ego footprint when the caller has no better number
EGO_WIDTH_M = 1.9      # [m]
S_BAR_M = 2.0          # [m] paper appendix: augmented distance for extra safety


def box_corners_batch(boxes: np.ndarray) -> np.ndarray:
    """boxes: (N, 5) [x, y, yaw, length, width]. Returns (N, 4, 2) corners, CCW from front-left."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    hl, hw = 0.5 * boxes[:, 3], 0.5 * boxes[:, 4]
    local = np.stack(
        [np.stack([hl, hw], -1), np.stack([-hl, hw], -1), np.stack([-hl, -hw], -1), np.stack([hl, -hw], -1)], axis=1
    )  # (N, 4, 2)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], axis=1)  # (N, 2, 2)
    return np.einsum("nij,nkj->nki", rot, local) + boxes[:, None, :2]


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise overlap of oriented boxes (separating axis theorem, touching counts).

    a: (S, 5), b: (N, 5) [x, y, yaw, length, width]. Returns (S, N) bool.
    """
    ca, cb = box_corners_batch(a), box_corners_batch(b)  # (S, 4, 2), (N, 4, 2)
    S, N = ca.shape[0], cb.shape[0]

    def axes(boxes: np.ndarray) -> np.ndarray:  # (K, 2, 2): the two edge normals of a rectangle
        yaw = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)[:, 2]
        u = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        return np.stack([u, np.stack([-u[:, 1], u[:, 0]], -1)], axis=1)

    ax = np.concatenate(
        [np.broadcast_to(axes(a)[:, None], (S, N, 2, 2)), np.broadcast_to(axes(b)[None], (S, N, 2, 2))], axis=2
    )  # (S, N, 4, 2)
    pa = np.einsum("snad,skd->snak", ax, ca)  # (S, N, 4 axes, 4 corners)
    pb = np.einsum("snad,nkd->snak", ax, cb)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))  # (S, N, 4)
    return ~separated.any(-1)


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
    arc, xy, yaw = sample_path(waypoints_ego, step_m)
    boxes = np.asarray(boxes_ego, dtype=np.float64).reshape(-1, 5)
    if boxes.shape[0] == 0:
        return float(arc[-1])
    ego = np.column_stack([xy, yaw, np.full_like(yaw, ego_length), np.full_like(yaw, ego_width)])
    blocked = boxes_overlap(ego, boxes).any(axis=1)  # (S,)
    if not blocked.any():
        return float(arc[-1])
    first = int(np.argmax(blocked))
    return 0.0 if first == 0 else float(arc[first - 1])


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
        b1, b2 = forecasts.at(0.5), forecasts.at(1.0)
    else:
        b1, b2 = forecasts
    return (
        free_distance(waypoints_ego, b1, ego_length, ego_width, step_m),
        free_distance(waypoints_ego, b2, ego_length, ego_width, step_m),
    )


def apply_margin(s_prime: float | np.ndarray, s_bar: float = S_BAR_M):
    """s_t = max(s_t' - s_bar, 0) (paper appendix)."""
    return np.maximum(np.asarray(s_prime, dtype=np.float64) - s_bar, 0.0)
