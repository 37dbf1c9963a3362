"""The LiDAR: a 360 deg sweep by ray casting (docs/DESIGN.md section 2).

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

from interfuser_lite.sensors.materials import REFLECT_BUILDING, REFLECT_GROUND
from interfuser_lite.sensors.mesh import SceneMesh, build_mesh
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
_DIRS_T = np.ascontiguousarray(_DIRS.T)                                                 # (3, 32 * 720)
_ORIGIN = np.array([LIDAR_X_M, 0.0, LIDAR_Z_M])


def _prisms(mesh: SceneMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every obstacle as a vertical convex prism: vertices (N, K, 2) [m] relative to the
    sensor, counter-clockwise, padded by repeating the last vertex; z0, z1 (N,) [m];
    reflectivity (N,). Boxes (actors, poles, housings) have K = 4; buildings their footprint."""
    origin = np.array([LIDAR_X_M, 0.0])
    polys, z0, z1, refl = [], [], [], []
    if len(mesh.boxes):
        b = mesh.boxes
        c, s = np.cos(b[:, 2])[:, None], np.sin(b[:, 2])[:, None]
        lx = b[:, 3:4] * np.array([[1, -1, -1, 1]])
        ly = b[:, 4:5] * np.array([[1, 1, -1, -1]])
        polys.append(np.stack([b[:, 0:1] + c * lx - s * ly, b[:, 1:2] + s * lx + c * ly], -1) - origin)
        z0.append(b[:, 5])
        z1.append(b[:, 6])
        refl.append(mesh.box_reflect)
    if mesh.buildings:
        k_max = max(4, max(len(fp) for fp, _ in mesh.buildings))
        pad = [np.concatenate([fp, np.repeat(fp[-1:], k_max - len(fp), 0)]) for fp, _ in mesh.buildings]
        if polys and k_max > 4:
            polys[0] = np.concatenate([polys[0], np.repeat(polys[0][:, -1:], k_max - 4, 1)], 1)
        polys.append(np.stack(pad) - origin)
        z0.append(np.zeros(len(pad)))
        z1.append(np.array([h for _, h in mesh.buildings]))
        refl.append(np.full(len(pad), REFLECT_BUILDING))
    if not polys:
        return np.zeros((0, 4, 2)), np.zeros(0), np.zeros(0), np.zeros(0)
    return np.concatenate(polys), np.concatenate(z0), np.concatenate(z1), np.concatenate(refl)


def _windows(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, K, 2) prisms -> (prism index, azimuth column) of every ray that may meet them.

    A convex shape not containing the sensor spans less than 180 deg of azimuth, from
    its leftmost to its rightmost vertex as seen from the sensor."""
    ang = np.arctan2(verts[..., 1], verts[..., 0])                       # (N, K)
    mid = verts.mean(1)
    centre = np.arctan2(mid[:, 1], mid[:, 0])
    rel = (ang - centre[:, None] + np.pi) % (2 * np.pi) - np.pi
    step = math.radians(AZIMUTH_STEP_DEG)
    lo = np.ceil((centre + rel.min(1)) / step).astype(np.int64)
    hi = np.floor((centre + rel.max(1)) / step).astype(np.int64)
    full = rel.max(1) - rel.min(1) >= np.pi                               # sensor (nearly) inside
    lo[full], hi[full] = 0, N_AZIMUTH - 1
    n = np.maximum(hi - lo + 1, 0)
    prism = np.repeat(np.arange(len(verts)), n)
    offset = np.arange(len(prism)) - np.repeat(np.cumsum(n) - n, n)
    return prism, (np.repeat(lo, n) + offset) % N_AZIMUTH


def cast(mesh: SceneMesh) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free ray casting. Returns (horizontal distance (32, 720) [m], inf where nothing
    is hit within range; reflectivity (32, 720)).

    One vectorised pass over all (obstacle, azimuth column) pairs in the obstacles'
    angular windows: a 2D Cyrus-Beck clip of the horizontal ray against the footprint
    gives the entry/exit distances, then each beam's height along the ray decides
    whether it enters through a wall, the roof or the floor of the prism, or misses.
    """
    dist = np.full((N_BEAMS, N_AZIMUTH), np.inf)
    refl = np.full((N_BEAMS, N_AZIMUTH), REFLECT_GROUND)
    # Ground: a downward beam meets z = 0 at horizontal distance z / tan(-elevation).
    down = ELEVATIONS_RAD < 0
    dist[down] = LIDAR_Z_M / np.tan(-ELEVATIONS_RAD[down])[:, None]
    verts, z0, z1, reflect = _prisms(mesh)
    if len(verts):
        edge = np.roll(verts, -1, axis=1) - verts                          # (N, K, 2)
        normal = np.stack([edge[..., 1], -edge[..., 0]], -1)               # outward for CCW
        num = np.einsum("nkd,nkd->nk", normal, verts)                      # n . (a - o), o = 0
        # Cull prisms out of range, and any the sensor is inside (an overlapping actor after
        # a collision would otherwise return every ray at distance 0).
        near = np.hypot(verts[..., 0], verts[..., 1]).min(1) <= RANGE_M
        inside = (num > 0).all(1)
        keep = near & ~inside
        verts, z0, z1, reflect, normal, num = verts[keep], z0[keep], z1[keep], reflect[keep], normal[keep], num[keep]
    if len(verts):
        prism, col = _windows(verts)
        nrm = normal[prism]                                                 # (P, K, 2)
        denom = nrm[..., 0] * _COS_AZ[col][:, None] + nrm[..., 1] * _SIN_AZ[col][:, None]   # (P, K)
        num_p = num[prism]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num_p / denom
        t_enter = np.where(denom < 0, t, -np.inf).max(1)                   # (P,)
        t_exit = np.where(denom > 0, t, np.inf).min(1)
        t_exit[((denom == 0) & (num_p < 0)).any(1)] = -np.inf              # parallel and outside
        # Heights: along the ray z(t) = LIDAR_Z + t tan(el); inside the prism's z span for
        # t in [ta, tb]. The hit is the first t inside both intervals (and ahead, t >= 0).
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (z0[prism][None] - LIDAR_Z_M) / _TAN_EL                    # (32, P)
            tb = (z1[prism][None] - LIDAR_Z_M) / _TAN_EL
        lo = np.maximum(np.maximum(t_enter[None], np.minimum(ta, tb)), 0.0)
        hi = np.minimum(t_exit[None], np.maximum(ta, tb))
        hit = lo <= hi
        beam, pair = np.nonzero(hit)
        key = beam * N_AZIMUTH + col[pair]
        t_hit = lo[beam, pair]
        flat = dist.reshape(-1)
        np.minimum.at(flat, key, t_hit)                                     # nearest hit per ray
        won = t_hit == flat[key]
        refl.reshape(-1)[key[won]] = reflect[prism[pair[won]]]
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
    out = np.empty((len(ray), 4), np.float32)
    for axis in range(3):  # 1D gathers are much faster than gathering rows of (R, 3)
        out[:, axis] = _ORIGIN[axis] + slant * _DIRS_T[axis][ray]
    fog = np.exp(-2.0 * weather.fog_density * slant)
    intensity = refl.ravel()[ray] * (1.0 - 0.5 * slant / RANGE_M) * fog + rng.normal(0.0, INTENSITY_NOISE, len(ray))
    out[:, 3] = np.clip(intensity, 0.0, 1.0)
    return out
