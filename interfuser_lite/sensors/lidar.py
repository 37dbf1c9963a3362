"""The LiDAR: a 360 deg sweep by ray casting (SPEC.md section 2).

32 beams from +10 to -30 deg elevation, one ray every 0.5 deg of azimuth (720 x 32 =
23,040 rays), 50 m range, mounted at x 1.3 m, z 2.5 m in the ego frame (x forward, y
left, z up, origin on the ground under the ego's centre). Rays hit the ground plane
z = 0, building walls, every actor's box (its full height) and the poles and lamp
housings of lights and signs.

Speed comes from casting in 2D first: a ray's horizontal path depends only on its
azimuth, so each box (or convex building) is intersected, with a vectorised slab test,
only with the azimuth columns inside its angular window; each elevation then turns the
horizontal entry/exit distances into a hit or a miss through the box's z span.

Each return gets range noise (Gaussian, RANGE_NOISE_M), random dropout (BASE_DROPOUT +
the weather's lidar_dropout) and an intensity in [0, 1] from the surface's
reflectivity, falling with range.
"""
from __future__ import annotations

import math

import numpy as np

from interfuser_lite.sensors.mesh import REFLECT_BUILDING, REFLECT_GROUND, SceneMesh, build_mesh
from interfuser_lite.world.scene import Scene
from interfuser_lite.world.weather import get_weather

N_BEAMS = 32                   # vertical channels
ELEVATION_MAX_DEG = 10.0       # [deg] top beam
ELEVATION_MIN_DEG = -30.0      # [deg] bottom beam
AZIMUTH_STEP_DEG = 0.5         # [deg] -> 720 columns
RANGE_M = 50.0                 # [m] maximum range
LIDAR_X_M, LIDAR_Z_M = 1.3, 2.5  # [m] mount, ego frame (y = 0)
RANGE_NOISE_M = 0.02           # [m] 1-sigma range noise
BASE_DROPOUT = 0.02            # fraction of returns lost in clear weather
INTENSITY_NOISE = 0.03         # 1-sigma, on [0, 1]

ELEVATIONS_RAD = np.radians(np.linspace(ELEVATION_MAX_DEG, ELEVATION_MIN_DEG, N_BEAMS))   # (32,)
N_AZIMUTH = int(round(360.0 / AZIMUTH_STEP_DEG))
AZIMUTHS_RAD = np.radians(np.arange(N_AZIMUTH) * AZIMUTH_STEP_DEG)                     # (720,) CCW from +x
_COS_AZ, _SIN_AZ = np.cos(AZIMUTHS_RAD), np.sin(AZIMUTHS_RAD)
_TAN_EL = np.tan(ELEVATIONS_RAD)[:, None]                                                # (32, 1)
_COS_EL = np.cos(ELEVATIONS_RAD)[:, None]
# Unit ray directions (32 * 720, 3), beam-major, ego frame; and the sensor's position.
_DIRS = np.stack([_COS_EL * _COS_AZ[None], _COS_EL * _SIN_AZ[None],
                  np.broadcast_to(np.sin(ELEVATIONS_RAD)[:, None], (N_BEAMS, N_AZIMUTH))], -1).reshape(-1, 3)
_ORIGIN = np.array([LIDAR_X_M, 0.0, LIDAR_Z_M])


def _window(corners_rel: np.ndarray) -> np.ndarray:
    """Azimuth column indices whose rays can meet a convex shape with corners (K, 2) relative to the sensor."""
    ang = np.arctan2(corners_rel[:, 1], corners_rel[:, 0])
    centre = math.atan2(corners_rel[:, 1].mean(), corners_rel[:, 0].mean())
    rel = (ang - centre + np.pi) % (2 * np.pi) - np.pi
    lo, hi = centre + rel.min(), centre + rel.max()
    if hi - lo >= np.pi:          # the sensor is (nearly) inside: every column
        return np.arange(N_AZIMUTH)
    step = math.radians(AZIMUTH_STEP_DEG)
    return np.arange(math.ceil(lo / step), math.floor(hi / step) + 1) % N_AZIMUTH


def _z_interval(t_enter: np.ndarray, t_exit: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """(n,) horizontal entry/exit distances -> (32, n) hit distance (inf: miss) through z in [z0, z1]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (z0 - LIDAR_Z_M) / _TAN_EL       # where the beam crosses the bottom ...
        tb = (z1 - LIDAR_Z_M) / _TAN_EL       # ... and the top of the z span
    t_lo = np.minimum(ta, tb)
    t_hi = np.maximum(ta, tb)
    lo = np.maximum(np.maximum(t_enter[None], t_lo), 0.0)
    hi = np.minimum(t_exit[None], t_hi)
    return np.where(lo <= hi, lo, np.inf)


def _keep_closer(dist: np.ndarray, refl: np.ndarray, cols: np.ndarray, t: np.ndarray, reflect: float) -> None:
    """Write hits t (32, n) into the columns `cols` of dist/refl where they are nearer."""
    cur = dist[:, cols]
    closer = t < cur
    if closer.any():
        dist[:, cols] = np.where(closer, t, cur)
        refl[:, cols] = np.where(closer, reflect, refl[:, cols])


def cast(mesh: SceneMesh) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free ray casting. Returns (horizontal distance (32, 720) [m], inf where nothing
    is hit within range; reflectivity (32, 720))."""
    dist = np.full((N_BEAMS, N_AZIMUTH), np.inf)
    refl = np.full((N_BEAMS, N_AZIMUTH), REFLECT_GROUND)
    # Ground: a downward beam meets z = 0 at horizontal distance z / tan(-elevation).
    down = ELEVATIONS_RAD < 0
    dist[down] = LIDAR_Z_M / np.tan(-ELEVATIONS_RAD[down])[:, None]
    origin = np.array([LIDAR_X_M, 0.0])
    reach = RANGE_M  # horizontal reach is at most the range

    # Boxes: actors, poles, lamp housings, sign plates (slab test in the box frame).
    for (bx, by, yaw, hl, hw, z0, z1), r in zip(mesh.boxes, mesh.box_reflect):
        rel = np.array([bx, by]) - origin
        if math.hypot(*rel) - math.hypot(hl, hw) > reach:
            continue
        c, s = math.cos(yaw), math.sin(yaw)
        corners = rel + np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]]) @ np.array([[c, s], [-s, c]])
        cols = _window(corners)
        if not len(cols):
            continue
        # Ray origin and directions in the box frame.
        ox, oy = -(c * rel[0] + s * rel[1]), -(-s * rel[0] + c * rel[1])
        dx = c * _COS_AZ[cols] + s * _SIN_AZ[cols]
        dy = -s * _COS_AZ[cols] + c * _SIN_AZ[cols]
        with np.errstate(divide="ignore", invalid="ignore"):
            tx1, tx2 = (-hl - ox) / dx, (hl - ox) / dx
            ty1, ty2 = (-hw - oy) / dy, (hw - oy) / dy
        t_enter = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
        t_exit = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
        t = _z_interval(np.nan_to_num(t_enter, nan=np.inf), np.nan_to_num(t_exit, nan=-np.inf), z0, z1)
        _keep_closer(dist, refl, cols, t, r)

    # Buildings: convex prisms, Cyrus-Beck clipping of each ray against the footprint's edges.
    for fp, h in mesh.buildings:
        rel = fp - origin
        if np.min(np.hypot(rel[:, 0], rel[:, 1])) > reach + np.ptp(rel, axis=0).max():
            continue
        cols = _window(rel)
        if not len(cols):
            continue
        edge = np.roll(rel, -1, axis=0) - rel
        normal = np.stack([edge[:, 1], -edge[:, 0]], 1)                    # outward (CCW footprint)
        denom = normal[:, :1] * _COS_AZ[cols][None] + normal[:, 1:] * _SIN_AZ[cols][None]   # (K, n)
        num = np.einsum("kd,kd->k", normal, rel)[:, None]                  # n . (a - o), o = 0 here
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        t_enter = np.where(denom < 0, t, -np.inf).max(0)
        t_exit = np.where(denom > 0, t, np.inf).min(0)
        parallel_out = ((denom == 0) & (num < 0)).any(0)
        t_exit = np.where(parallel_out, -np.inf, t_exit)
        _keep_closer(dist, refl, cols, _z_interval(t_enter, t_exit, 0.0, h), REFLECT_BUILDING)

    dist = np.where(dist / _COS_EL <= RANGE_M, dist, np.inf)
    return dist, refl


def sweep(scene: Scene, rng: np.random.Generator, mesh: SceneMesh | None = None) -> np.ndarray:
    """One LiDAR sweep of `scene`. Returns (N, 4) float32: x, y, z [m] ego frame, intensity [0, 1].

    rng: the noise source (range noise, dropout, intensity noise). mesh: the frame's
    `build_mesh` when the cameras already built it.
    """
    weather = get_weather(scene.weather)
    if mesh is None:
        mesh = build_mesh(scene, weather)
    dist, refl = cast(mesh)
    hit = np.isfinite(dist)
    hit &= rng.random(hit.shape) >= BASE_DROPOUT + weather.lidar_dropout     # dropout, per ray
    ray = np.flatnonzero(hit)
    slant = (dist / _COS_EL).ravel()[ray]
    slant += rng.normal(0.0, RANGE_NOISE_M, len(ray))                       # range noise
    xyz = _ORIGIN + slant[:, None] * _DIRS[ray]
    fog = np.exp(-2.0 * weather.fog_density * slant)
    intensity = refl.ravel()[ray] * (1.0 - 0.5 * slant / RANGE_M) * fog + rng.normal(0.0, INTENSITY_NOISE, len(ray))
    out = np.empty((len(ray), 4), np.float32)
    out[:, :3] = xyz
    out[:, 3] = np.clip(intensity, 0.0, 1.0)
    return out
