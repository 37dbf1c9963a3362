"""The static map's geometry for the sensors, world frame, prepared once per StaticMap:
ground layers (road, sidewalks, crosswalks, markings) and buildings (walls, roof fans,
window bands), cached by map (`static_cache`). `mesh.build_mesh` selects what is in range.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.sensors.materials import (
    CROSSWALK_RGB,
    GLASS_RGB,
    MARKING_RGB,
    ROAD_RGB,
    SIDEWALK_RGB,
    WINDOW_NIGHT_RGB,
    shade,
)
from interfuser_lite.world.scene import StaticMap

FLOOR_M = 3.2                 # [m] storey height: one band of windows per floor
WINDOW_FIRST_M = 1.3          # [m] bottom of the ground floor's windows
WINDOW_BAND_M = 1.4           # [m] height of a window band
WINDOW_INSET_M = 1.0          # [m] from each end of a wall


def _window_bands(fp: np.ndarray, nxt: np.ndarray, n2: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Ribbon windows: one band per floor on each wall long enough, 2 cm proud of it.

    Returns quads (M, 4, 3) and normals (M, 3), world frame."""
    quads, normals = [], []
    for a, b, n in zip(fp, nxt, n2):
        length = float(np.linalg.norm(b - a))
        if length < 2 * WINDOW_INSET_M + 1.0:
            continue
        u = (b - a) / length
        a2, b2 = a + u * WINDOW_INSET_M + 0.02 * n, b - u * WINDOW_INSET_M + 0.02 * n
        z = WINDOW_FIRST_M
        while z + WINDOW_BAND_M < h - 0.5:
            quads.append([[*a2, z], [*b2, z], [*b2, z + WINDOW_BAND_M], [*a2, z + WINDOW_BAND_M]])
            normals.append([n[0], n[1], 0.0])
            z += FLOOR_M
    return np.array(quads, float).reshape(-1, 4, 3), np.array(normals, float).reshape(-1, 3)


class StaticCache:
    """Static map geometry in the world frame, prepared once per StaticMap."""

    def __init__(self, static: StaticMap) -> None:
        self.static = static
        self.layers = []
        for name, polys, rgb in (("road", static.road, ROAD_RGB), ("sidewalk", static.sidewalks, SIDEWALK_RGB),
                                 ("crosswalk", static.crosswalks, CROSSWALK_RGB),
                                 ("marking", static.lane_markings, MARKING_RGB)):
            polys = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polys]
            polys = [p for p in polys if len(p) >= 3]
            if not polys:
                continue
            verts = np.concatenate(polys)
            starts = np.cumsum([0] + [len(p) for p in polys])
            centre = np.stack([p.mean(0) for p in polys])
            radius = np.array([np.linalg.norm(p - c, axis=1).max() for p, c in zip(polys, centre)])
            vert_poly = np.repeat(np.arange(len(polys)), np.diff(starts))   # polygon of each vertex
            self.layers.append((name, verts, starts, centre, radius, rgb, vert_poly))
        # Buildings: walls (one quad per footprint edge) and roof (a fan of quads), world frame.
        fps, heights, quads, normals, rgb, quad_b, window, starts = [], [], [], [], [], [], [], [0]
        for b in static.buildings:
            fp = np.asarray(b.footprint, dtype=np.float64).reshape(-1, 2)
            if len(fp) < 3:
                continue
            # Counter-clockwise, so that the outward normal of edge (p, q) is (q - p) turned right.
            area2 = np.sum(fp[:, 0] * np.roll(fp[:, 1], -1) - np.roll(fp[:, 0], -1) * fp[:, 1])
            if area2 < 0:
                fp = fp[::-1].copy()
            h, k = float(b.height), len(fp)
            nxt = np.roll(fp, -1, axis=0)
            edge = nxt - fp
            n2 = np.stack([edge[:, 1], -edge[:, 0]], 1) / np.linalg.norm(edge, axis=1, keepdims=True)
            z0, z1 = np.zeros((k, 1)), np.full((k, 1), h)
            walls = np.stack([np.hstack([fp, z0]), np.hstack([nxt, z0]), np.hstack([nxt, z1]), np.hstack([fp, z1])], 1)
            fan = [[0, i, min(i + 1, k - 1), min(i + 2, k - 1)] for i in range(1, k - 1, 2)]
            roof = np.concatenate([fp[np.array(fan)], np.full((len(fan), 4, 1), h)], -1)
            q = np.concatenate([walls, roof])
            n = np.concatenate([np.hstack([n2, np.zeros((k, 1))]), np.tile([[0.0, 0.0, 1.0]], (len(fan), 1))])
            index = len(fps)
            bands, band_n = _window_bands(fp, nxt, n2, h)
            fps.append(fp)
            heights.append(h)
            quads += [q, bands]
            normals += [n, band_n]
            rgb += [np.array(b.color, float)[None] * shade(n)[:, None],
                    np.array(GLASS_RGB, float)[None] * shade(band_n)[:, None]]
            quad_b.append(np.full(len(q) + len(bands), index))
            window.append(np.r_[np.zeros(len(q), bool), np.ones(len(bands), bool)])
            starts.append(starts[-1] + k)
        self.footprints, self.heights = fps, np.array(heights)
        self.n_buildings = len(fps)
        if fps:
            self.b_quads, self.b_normals = np.concatenate(quads), np.concatenate(normals)
            self.b_rgb, self.b_quad_building = np.concatenate(rgb), np.concatenate(quad_b)
            self.b_window = np.concatenate(window)     # (Qb,) the quad is a band of windows
            # At night, windows glow (lit rooms) instead of reflecting the sky.
            # Some floors are lit (a fixed pseudo-random ~40%), the others stay dark glass.
            lit = self.b_window & (((np.arange(len(self.b_window)) * 2654435761) % 97) < 40)
            self.b_window_lit = lit
            self.b_rgb_night = np.where(lit[:, None], np.array(WINDOW_NIGHT_RGB, float)[None], self.b_rgb)
            self.edge_a = np.concatenate(fps)
            self.edge_b = np.concatenate([np.roll(fp, -1, axis=0) for fp in fps])
            e = self.edge_b - self.edge_a
            self.edge_n = np.stack([e[:, 1], -e[:, 0]], 1)
            self.edge_starts = np.array(starts)
            self.b_centre = np.stack([fp.mean(0) for fp in fps])
            self.b_radius = np.array([np.linalg.norm(fp - c, axis=1).max() for fp, c in zip(fps, self.b_centre)])


_CACHE: dict[int, StaticCache] = {}


def static_cache(static: StaticMap) -> StaticCache:
    key = id(static)
    cached = _CACHE.get(key)
    if cached is None or cached.static is not static:
        if len(_CACHE) > 16:  # a handful of towns at most; keep memory bounded
            _CACHE.clear()
        cached = _CACHE[key] = StaticCache(static)
    return cached
