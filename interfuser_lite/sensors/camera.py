"""Pinhole cameras of the sensor rig (docs/DESIGN.md section 2) and their projection.

Frames: the ego frame of `world/geometry.py` (origin at the ego's centre on the ground,
x forward, y left, z up, metres). A camera sits at (x_m, y_m, z_m) in the ego frame and
looks horizontally along its yaw (counter-clockwise from the ego's x axis, so the LEFT
camera has yaw +60 deg because y points left). Its own frame:
  forward = depth along the optical axis, left, up.

Pixels: u is the column, v the row, both in array-index units with pixel centres at
integers (pixel (r, c) of the image covers u in [c - 0.5, c + 0.5)). The principal point is
the image centre ((W - 1) / 2, (H - 1) / 2), so a centre crop is centred on the optical
axis. Square pixels: fx = fy = (W / 2) / tan(fov / 2).

    u = cx - fx * left / forward,   v = cy - fy * up / forward.

The renderer (`render`) draws a frame's `mesh.SceneMesh` with OpenCV polygon fills at
1/16 px vertex precision, in painter's order: a cached background (sky gradient,
grass), the flat ground layers (road, sidewalks, crosswalks, lane paint), then the
per-pixel light and fog of the ground (precomputed images per camera and weather),
then every 3D face far to near (back faces and faces outside the view culled, faces
crossing the near plane clipped), each with one colour already lit and fogged at its
distance; rain streaks last. Night adds the ego's headlight beams on the ground, lit
windows, lamps and headlights that ignore the ambient light.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from interfuser_lite.sensors.materials import CROSSWALK_RGB, GRASS_RGB, MARKING_RGB, ROAD_RGB, SIDEWALK_RGB
from interfuser_lite.sensors.mesh import SceneMesh, build_mesh
from interfuser_lite.world.scene import Scene
from interfuser_lite.world.weather import Weather, get_weather

IMAGE_W = 400               # [px] lite camera width (the paper's is 800)
IMAGE_H = 300               # [px]
FOV_DEG = 100.0             # [deg] horizontal field of view
CAMERA_X_M = 1.3            # [m] mount, ego frame
CAMERA_Z_M = 2.3            # [m]
SIDE_YAW_DEG = 60.0         # [deg] left camera +60, right camera -60
NEAR_M = 0.3                # [m] near clipping plane: geometry closer than this is cut away


@dataclass(frozen=True)
class Camera:
    """A horizontal pinhole camera on the ego vehicle."""

    name: str
    yaw_rad: float                 # [rad] CCW from the ego's x axis
    x_m: float = CAMERA_X_M        # [m] ego frame
    y_m: float = 0.0
    z_m: float = CAMERA_Z_M
    width: int = IMAGE_W           # [px]
    height: int = IMAGE_H          # [px]
    fov_deg: float = FOV_DEG       # [deg] horizontal

    @functools.cached_property
    def fx(self) -> float:
        """Focal length [px]; fy = fx (square pixels)."""
        return 0.5 * self.width / math.tan(math.radians(0.5 * self.fov_deg))

    @functools.cached_property
    def cx(self) -> float:
        return 0.5 * (self.width - 1)

    @functools.cached_property
    def cy(self) -> float:
        return 0.5 * (self.height - 1)

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) K matrix for the (right, down, forward) convention used by OpenCV."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fx, self.cy], [0.0, 0.0, 1.0]])

    def to_camera(self, points_ego: np.ndarray) -> np.ndarray:
        """(N, 3) ego-frame points [m] -> (N, 3) camera-frame (forward, left, up) [m]."""
        p = np.asarray(points_ego, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_ego must be (N, 3) [m] in the ego frame; got shape {p.shape}")
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy, dz = p[:, 0] - self.x_m, p[:, 1] - self.y_m, p[:, 2] - self.z_m
        return np.stack([c * dx + s * dy, -s * dx + c * dy, dz], axis=1)

    def project_camera(self, cam: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame (forward, left, up) -> (N, 2) pixels (u, v); forward must be > 0."""
        inv = 1.0 / cam[:, 0]
        return np.stack([self.cx - self.fx * cam[:, 1] * inv, self.cy - self.fx * cam[:, 2] * inv], axis=1)

    def project(self, points_ego: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinhole projection of ego-frame points.

        points_ego: (N, 3) [m], ego frame. Returns (uv (N, 2) [px], depth (N,) [m]) with
        depth along the optical axis; uv is NaN where depth <= 0 (behind the camera).
        A point is in the image when depth > 0, -0.5 <= u < W - 0.5 and -0.5 <= v < H - 0.5.
        """
        cam = self.to_camera(points_ego)
        depth = cam[:, 0]
        uv = np.full((len(cam), 2), np.nan)
        front = depth > 0
        uv[front] = self.project_camera(cam[front])
        return uv, depth

    def in_image(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """(N,) bool: projected points that land on the image."""
        with np.errstate(invalid="ignore"):
            return ((depth > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < self.width - 0.5)
                    & (uv[:, 1] >= -0.5) & (uv[:, 1] < self.height - 0.5))

    def scaled(self, width: int, height: int) -> "Camera":
        """The same camera geometry at another resolution (e.g. the paper's 800x600)."""
        return Camera(self.name, self.yaw_rad, self.x_m, self.y_m, self.z_m, width, height, self.fov_deg)


def make_rig(width: int = IMAGE_W, height: int = IMAGE_H) -> dict[str, Camera]:
    """The three cameras of docs/DESIGN.md section 2, keyed "front", "left", "right"."""
    side = math.radians(SIDE_YAW_DEG)
    return {
        "front": Camera("front", 0.0, width=width, height=height),
        "left": Camera("left", +side, width=width, height=height),
        "right": Camera("right", -side, width=width, height=height),
    }


RIG: dict[str, Camera] = make_rig()


def focus_fov_deg(camera: Camera, crop_px: int) -> float:
    """Horizontal angle [deg] covered by a centre crop of `crop_px` pixels (no scaling)."""
    return math.degrees(2.0 * math.atan(0.5 * crop_px / camera.fx))


# ------------------------------------------------------------------------------------------
# The renderer: convex polygons, near-plane clipping, painter's order, OpenCV fills.
# ------------------------------------------------------------------------------------------
SHIFT = 4                    # fractional bits of cv2 polygon vertices: 1/16 px accuracy
NEAR_GROUND_M = 1.0          # [m] ground is invisible closer than ~2.6 m (below the image): clip early
RAIN_STREAKS = 160           # streaks per frame at rain = 1
RAIN_BRIGHTEN = 1.2          # streak colour = the weather's fog colour x this
WET_ROAD_DARKEN = 0.3        # road colour x (1 - this * rain)
BEAM_GAIN = 1.1              # ego headlight strength on lit surfaces (added to the ambient light)
BEAM_HALF_ANGLE_RAD = 0.38   # 1/e half-width of the beam pattern
BEAM_NEAR_M = 12.0           # [m] beyond this ahead of the bumper the beam falls off as 1/d^2
EGO_BUMPER_X_M = 2.3         # [m] ego frame: where the beams start


def beam_gain(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Extra light [0..BEAM_GAIN] from the ego's headlights at ego-frame ground points (x, y) [m]."""
    d = np.asarray(x, dtype=np.float64) - EGO_BUMPER_X_M
    ang = np.arctan2(np.abs(y), np.maximum(d, 1e-3))
    fall = np.minimum(1.0, (BEAM_NEAR_M / np.maximum(d, 1e-3)) ** 2)
    return np.where(d > 0, BEAM_GAIN * np.exp(-(ang / BEAM_HALF_ANGLE_RAD) ** 2) * fall, 0.0)


@dataclass
class _Look:
    """Per (camera, weather) images that never change: the background and the ground's light/fog."""

    background: np.ndarray          # (H, W, 3) uint8: sky gradient above the horizon, grass below
    ground_gain: np.ndarray | None  # (H, W, 3) uint8: light x fog transmittance x 255 (None: identity)
    ground_fog: np.ndarray | None   # (H, W, 3) uint8: fog colour x (1 - transmittance)


@functools.lru_cache(maxsize=64)
def _look(camera: Camera, weather: Weather) -> _Look:
    H, W = camera.height, camera.width
    v = np.arange(H, dtype=np.float64)[:, None]
    u = np.arange(W, dtype=np.float64)[None, :]
    tint = np.array(weather.tint_rgb)
    sky = np.array(weather.sky_rgb, dtype=np.float64)
    zenith = sky * np.array([0.72, 0.8, 0.95])
    # Sky: zenith colour at the top row blending to the horizon colour at the horizon.
    w = np.clip(v / max(camera.cy, 1.0), 0.0, 1.0)[..., None]          # (H, 1, 1)
    bg = np.broadcast_to(zenith * (1 - w) + sky * w, (H, W, 3)).copy()
    below = (v > camera.cy)[..., 0]
    bg[below] = np.array(GRASS_RGB) * tint
    background = np.clip(np.rint(bg), 0, 255).astype(np.uint8)
    if weather.fog_density <= 0 and weather.light == 1.0 and not weather.headlights:
        return _Look(background, None, None)
    # Where each pixel's ray meets the ground (rows below the horizon only).
    dv = np.maximum(v - camera.cy, 1e-6)                                   # (H, 1)
    t = camera.z_m * camera.fx / dv                                        # forward distance [m]
    left = -(u - camera.cx) / camera.fx * t                                # (H, W)
    dist = np.sqrt(t ** 2 + left ** 2 + camera.z_m ** 2)
    c, s = math.cos(camera.yaw_rad), math.sin(camera.yaw_rad)
    x, y = camera.x_m + c * t - s * left, camera.y_m + s * t + c * left
    gain = np.full((H, W), weather.light)
    if weather.headlights:
        gain = gain + beam_gain(x, y)
    trans = np.exp(-weather.fog_density * dist)
    g = np.where(v > camera.cy, np.minimum(gain, 1.0) * trans, 1.0)
    f = np.where(v > camera.cy, 1.0 - trans, 0.0)
    ground_gain = np.clip(np.rint(np.repeat(g[..., None], 3, 2) * 255), 0, 255).astype(np.uint8)
    ground_fog = np.clip(np.rint(f[..., None] * np.array(weather.fog_rgb)), 0, 255).astype(np.uint8)
    return _Look(background, ground_gain, ground_fog)


def _clip_near(poly: np.ndarray, near: float) -> list[list[float]]:
    """Sutherland-Hodgman against the plane forward = near. poly: (K, 3) camera frame.

    Plain Python floats: for a handful of vertices this beats numpy's per-call overhead."""
    pts = poly.tolist()
    out = []
    for i, a in enumerate(pts):
        b = pts[(i + 1) % len(pts)]
        ina, inb = a[0] >= near, b[0] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[0]) / (b[0] - a[0])
            out.append([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])])
    return out


def _clipped_pixels(camera: Camera, poly: list) -> np.ndarray:
    """Clipped polygon (list of camera-frame vertices, forward >= near) -> int32 (K, 2) pixels << SHIFT."""
    scale = 1 << SHIFT
    fx, cx, cy = camera.fx, camera.cx, camera.cy
    return np.array([[round((cx - fx * left / fwd) * scale), round((cy - fx * up / fwd) * scale)]
                     for fwd, left, up in poly], dtype=np.int32)


def _to_pixels(camera: Camera, cam: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 2) int32 pixels scaled by 2**SHIFT.

    Only meaningful where forward > 0; other points get a dummy depth (their polygons are
    clipped first and projected with `_clipped_pixels`)."""
    inv = camera.fx * (1 << SHIFT) / np.maximum(cam[..., 0], 1e-3)
    out = np.empty(cam.shape[:-1] + (2,), np.float64)
    out[..., 0] = camera.cx * (1 << SHIFT) - cam[..., 1] * inv
    out[..., 1] = camera.cy * (1 << SHIFT) - cam[..., 2] * inv
    np.clip(out, -2.0**28, 2.0**28, out=out)
    return np.rint(out).astype(np.int32)


def _draw_ground(img: np.ndarray, camera: Camera, verts: np.ndarray, starts: np.ndarray,
                 rgb: tuple[int, int, int]) -> None:
    """Fill flat ground polygons (z = 0). verts (M, 2) ego frame, polygon p = verts[starts[p]:starts[p+1]]."""
    c, s = math.cos(camera.yaw_rad), math.sin(camera.yaw_rad)
    dx, dy = verts[:, 0] - camera.x_m, verts[:, 1] - camera.y_m
    fwd = c * dx + s * dy
    left = -s * dx + c * dy
    tan_half = math.tan(math.radians(0.5 * camera.fov_deg))
    first = starts[:-1]
    fmax = np.maximum.reduceat(fwd, first)
    fmin = np.minimum.reduceat(fwd, first)
    out_left = np.minimum.reduceat(left - tan_half * fwd, first) > 0
    out_right = np.minimum.reduceat(-left - tan_half * fwd, first) > 0
    keep = np.flatnonzero((fmax > NEAR_GROUND_M) & ~out_left & ~out_right)
    if not len(keep):
        return
    cam = np.stack([fwd, left, np.full_like(fwd, -camera.z_m)], 1)
    pix = _to_pixels(camera, cam)
    for p in keep:
        a, b = starts[p], starts[p + 1]
        if fmin[p] >= NEAR_GROUND_M:
            cv2.fillConvexPoly(img, pix[a:b], rgb, cv2.LINE_8, SHIFT)
        else:
            poly = _clip_near(cam[a:b], NEAR_GROUND_M)
            if len(poly) >= 3:
                cv2.fillConvexPoly(img, _clipped_pixels(camera, poly), rgb, cv2.LINE_8, SHIFT)


def face_colours(mesh: SceneMesh, weather: Weather, eye: np.ndarray) -> list:
    """(Q,) list of RGB int tuples: base colour x tint x light (+ headlights), blended to fog
    with the face's distance from the eye; lamps (emissive) skip tint and light."""
    if len(mesh.quads) == 0:
        return []
    centre = mesh.quads.mean(axis=1)                                     # (Q, 3)
    dist = np.linalg.norm(centre - eye, axis=1)
    gain = np.full(len(centre), weather.light)
    if weather.headlights:
        gain = np.minimum(gain + beam_gain(centre[:, 0], centre[:, 1]), 1.0)
    lit = mesh.rgb * np.array(weather.tint_rgb)[None] * gain[:, None]
    rgb = np.where(mesh.emissive[:, None], mesh.rgb, lit)
    trans = np.exp(-weather.fog_density * dist)[:, None]
    rgb = rgb * trans + np.array(weather.fog_rgb)[None] * (1 - trans)
    return np.clip(np.rint(rgb), 0, 255).astype(np.int32).tolist()


def _draw_quads(img: np.ndarray, camera: Camera, mesh: SceneMesh, colours: list) -> None:
    """Painter's fill of the mesh's faces (already sorted far to near) seen by `camera`."""
    if len(mesh.quads) == 0:
        return
    # Back faces culled; the rig's cameras share one optical centre, so this is done once.
    eye = (camera.x_m, camera.y_m, camera.z_m)
    if ("facing", eye) not in mesh.memo:
        facing = np.einsum("qd,qd->q", mesh.normals, np.array(eye) - mesh.quads[:, 0]) > 0
        idx = np.flatnonzero(facing)
        q = mesh.quads[idx]
        mesh.memo[("facing", eye)] = (idx, q[..., 0] - eye[0], q[..., 1] - eye[1], q[..., 2] - eye[2])
    idx, dx, dy, dz = mesh.memo[("facing", eye)]
    c, s = math.cos(camera.yaw_rad), math.sin(camera.yaw_rad)
    fwd = c * dx + s * dy
    left = -s * dx + c * dy
    th = math.tan(math.radians(0.5 * camera.fov_deg))
    tv = th * camera.height / camera.width
    # Frustum culling: a face is dropped when all its corners are beyond one side plane.
    sides = np.stack([left - th * fwd, -left - th * fwd, dz - tv * fwd, -dz - tv * fwd])   # (4, Q', 4)
    outside = (sides.min(axis=2) > 0).any(axis=0)
    keep = (fwd.max(1) > NEAR_M) & ~outside
    cam = np.stack([fwd, left, dz], -1)                                    # (Q', 4, 3)
    pix = _to_pixels(camera, cam)
    direct = fwd.min(1) >= NEAR_M
    for j in np.flatnonzero(keep):
        colour = colours[idx[j]]
        if direct[j]:
            cv2.fillConvexPoly(img, pix[j], colour, cv2.LINE_8, SHIFT)
        else:
            poly = _clip_near(cam[j], NEAR_M)
            if len(poly) >= 3:
                cv2.fillConvexPoly(img, _clipped_pixels(camera, poly), colour, cv2.LINE_8, SHIFT)


def _draw_rain(img: np.ndarray, rain: float, rng: np.random.Generator, rgb: tuple[int, int, int]) -> None:
    """Rain streaks: short light lines slanted a little (wind), random per frame.

    Drawn opaque in one polylines call, in a colour a little brighter than the weather's
    haze (what a 30% white blend over the scene looks like; a real blend costs ~10x more)."""
    n = int(RAIN_STREAKS * rain)
    if n <= 0:
        return
    H, W = img.shape[:2]
    x0 = rng.uniform(0, W, n)
    y0 = rng.uniform(0, H, n)
    length = rng.uniform(0.04, 0.09, n) * H
    seg = np.stack([np.stack([x0, y0], 1), np.stack([x0 + 0.22 * length, y0 + length], 1)], 1)
    cv2.polylines(img, np.rint(seg).astype(np.int32), False, rgb, 1, cv2.LINE_8)


def ground_colours(weather: Weather) -> dict[str, tuple[int, int, int]]:
    """Ground layer colours under a weather's tint (light and fog are applied per pixel later)."""
    tint = np.array(weather.tint_rgb)
    wet = 1.0 - WET_ROAD_DARKEN * weather.rain
    base = {"road": np.array(ROAD_RGB) * wet, "sidewalk": np.array(SIDEWALK_RGB) * (0.5 + 0.5 * wet),
            "crosswalk": np.array(CROSSWALK_RGB) * (0.6 + 0.4 * wet),
            "marking": np.array(MARKING_RGB) * (0.6 + 0.4 * wet)}
    return {k: tuple(int(x) for x in np.clip(np.rint(v * tint), 0, 255)) for k, v in base.items()}


def render(scene: Scene, camera: Camera, mesh: SceneMesh | None = None,
           rng: np.random.Generator | None = None, colours: list | None = None) -> np.ndarray:
    """Draw what `camera` sees of `scene`. Returns (H, W, 3) uint8 RGB.

    mesh: the frame's `build_mesh(scene, weather)` when several cameras share it;
    rng: random source of the rain streaks (default: seeded from the scene time, so a
    frame renders the same twice); colours: `face_colours(...)` for the mesh, shared too.
    """
    weather = get_weather(scene.weather)
    if mesh is None:
        mesh = build_mesh(scene, weather)
    if colours is None:
        colours = face_colours(mesh, weather, np.array([camera.x_m, camera.y_m, camera.z_m]))
    look = _look(camera, weather)
    img = look.background.copy()
    ground_rgb = ground_colours(weather)
    for name, verts, starts, _ in mesh.ground:
        _draw_ground(img, camera, verts, starts, ground_rgb[name])
    if look.ground_gain is not None:
        cv2.multiply(img, look.ground_gain, dst=img, scale=1.0 / 255.0)
        cv2.add(img, look.ground_fog, dst=img)
    _draw_quads(img, camera, mesh, colours)
    if weather.rain > 0:
        if rng is None:
            rng = np.random.default_rng(int(round(scene.t_s * 1000)) & 0xFFFFFFFF)
        streak = tuple(int(min(255, c * RAIN_BRIGHTEN)) for c in weather.fog_rgb)
        _draw_rain(img, weather.rain, rng, streak)
    return img
