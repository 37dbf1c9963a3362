"""Frames and planar geometry shared by the world and everything downstream.

Frames (docs/DESIGN.md section 2), defined here once:
- world frame: x east, y north, z up [m]; yaw counter-clockwise from +x [rad].
- ego frame: origin at the ego vehicle's centre on the ground, x forward, y left, z up.
"""
from __future__ import annotations

import numpy as np


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def rotation(yaw_rad: float) -> np.ndarray:
    """(2, 2) matrix rotating vectors by yaw_rad counter-clockwise."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def world_to_ego(points_world: np.ndarray, ego_xy: np.ndarray, ego_yaw_rad: float) -> np.ndarray:
    """points_world: (..., 2) [m], world frame. Returns (..., 2) [m], ego frame."""
    d = np.asarray(points_world, dtype=np.float64) - np.asarray(ego_xy, dtype=np.float64)
    c, s = np.cos(ego_yaw_rad), np.sin(ego_yaw_rad)
    # R(-yaw) @ d, written out so it broadcasts over leading dimensions.
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def ego_to_world(points_ego: np.ndarray, ego_xy: np.ndarray, ego_yaw_rad: float) -> np.ndarray:
    """points_ego: (..., 2) [m], ego frame. Returns (..., 2) [m], world frame."""
    p = np.asarray(points_ego, dtype=np.float64)
    c, s = np.cos(ego_yaw_rad), np.sin(ego_yaw_rad)
    out = np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1)
    return out + np.asarray(ego_xy, dtype=np.float64)


def box_corners(x: float, y: float, yaw_rad: float, length: float, width: float) -> np.ndarray:
    """Corners of an oriented box, (4, 2) [m], counter-clockwise from front-left.

    length, width: full extents [m] along and across the heading.
    """
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    return local @ rotation(yaw_rad).T + np.array([x, y])


def _project(corners: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    p = corners @ axis
    return float(p.min()), float(p.max())


def convex_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """True when two convex polygons (N, 2) and (M, 2) overlap (separating axis theorem).

    Touching edges count as overlap, so a collision is never missed at contact.
    """
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for ex, ey in edges:
            axis = np.array([-ey, ex])
            amin, amax = _project(a, axis)
            bmin, bmax = _project(b, axis)
            if amax < bmin or bmax < amin:
                return False
    return True
