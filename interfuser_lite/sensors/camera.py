"""Pinhole cameras of the sensor rig (SPEC.md section 2) and their projection.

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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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

    @property
    def fx(self) -> float:
        """Focal length [px]; fy = fx (square pixels)."""
        return 0.5 * self.width / math.tan(math.radians(0.5 * self.fov_deg))

    @property
    def cx(self) -> float:
        return 0.5 * (self.width - 1)

    @property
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
    """The three cameras of SPEC.md section 2, keyed "front", "left", "right"."""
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
