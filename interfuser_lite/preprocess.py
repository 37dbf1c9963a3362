"""Raw sensors -> model inputs: view crops, the focus view, LiDAR BEV, normalisation.

docs/DESIGN.md section 2. Two presets give the same token grid (front 7x7, sides and focus
4x4, LiDAR 7x7) at two resolutions:

| view        | `lite` (400x300 cameras)          | `paper` (800x600 cameras)         |
| ----------- | --------------------------------- | --------------------------------- |
| front       | shorter side -> 128, centre 112   | shorter side -> 256, centre 224   |
| left, right | shorter side -> 80, centre 64     | shorter side -> 160, centre 128   |
| focus       | centre 64 of the RAW front image  | centre 128 of the RAW front image |
| LiDAR BEV   | 0.25 m cells -> 112 x 112         | 0.125 m cells -> 224 x 224        |

The focus view is a crop without scaling: 64 of the front camera's 400 pixels is
about 21.6 deg of its 100 deg field of view, so a distant traffic light covers
~2.3x more of the focus input than of the (downscaled) front input.

Images are (H, W, 3) uint8 RGB as the cameras render them; crops come out channels
first, (3, H, W) uint8, ready to stack into a batch. `to_model_input` turns them into
float32 normalised with the ImageNet statistics (the usual choice for ResNet
backbones; our backbones are trained from scratch, but the normalisation keeps
inputs zero-mean, unit-scale and matches the reference implementation).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from interfuser_lite.bev import BevGrid, bev_histogram

IMAGENET_MEAN = (0.485, 0.456, 0.406)  # RGB, of images scaled to [0, 1]
IMAGENET_STD = (0.229, 0.224, 0.225)
VIEWS = ("front", "left", "right", "focus")
RAW_KEYS = {"front": "rgb_front", "left": "rgb_left", "right": "rgb_right"}


@dataclass(frozen=True)
class Preset:
    """Input geometry of one model resolution. All sizes are pixels, cells metres."""

    name: str
    camera_hw: tuple[int, int]  # (H, W) of the raw camera images this preset expects
    front_resize: int           # front: shorter side resized to this ...
    front_crop: int             # ... then a centre square crop of this side
    side_resize: int            # left/right: shorter side resized to this ...
    side_crop: int              # ... then a centre square crop
    focus_crop: int             # focus: centre square crop of the raw front image, no scaling
    lidar_cell_m: float         # BEV cell size [m]; the 28 m x 28 m grid has 28 / cell cells a side

    @property
    def bev_grid(self) -> BevGrid:
        return BevGrid(cell_m=self.lidar_cell_m)


PRESETS: dict[str, Preset] = {
    "lite": Preset("lite", (300, 400), 128, 112, 80, 64, 64, 0.25),
    "paper": Preset("paper", (600, 800), 256, 224, 160, 128, 128, 0.125),
}


def get_preset(preset: str | Preset) -> Preset:
    if isinstance(preset, Preset):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}") from None


def _check_image(name: str, image: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    image = np.asarray(image)
    expected = (hw[0], hw[1], 3)
    if image.shape != expected or image.dtype != np.uint8:
        raise ValueError(
            f"{name}: expected a {expected} uint8 RGB image (H, W, 3) from the camera, got "
            f"shape {image.shape} dtype {image.dtype}; render at the preset's camera size, "
            f"or choose the preset that matches it"
        )
    return image


def resize_shorter(image: np.ndarray, shorter: int) -> np.ndarray:
    """(H, W, 3) -> shorter side `shorter` pixels, aspect kept (INTER_AREA when shrinking)."""
    h, w = image.shape[:2]
    scale = shorter / min(h, w)
    if h <= w:
        size = (int(round(w * scale)), shorter)  # cv2 sizes are (W, H)
    else:
        size = (shorter, int(round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
    return cv2.resize(image, size, interpolation=interp)


def centre_crop(image: np.ndarray, side: int) -> np.ndarray:
    """(H, W, ...) -> (side, side, ...) centre crop; rows/cols (H - side) // 2 onwards."""
    h, w = image.shape[:2]
    if side > h or side > w:
        raise ValueError(f"cannot centre-crop {side}x{side} from a {h}x{w} image")
    top, left = (h - side) // 2, (w - side) // 2
    return image[top:top + side, left:left + side]


def crop_views(raw: dict[str, np.ndarray], preset: str | Preset = "lite") -> dict[str, np.ndarray]:
    """Raw camera images -> the four model views.

    raw: {"rgb_front", "rgb_left", "rgb_right": (H, W, 3) uint8 RGB} (the SensorRig's
    output; other keys ignored), H, W = preset.camera_hw. Returns {"front": (3, Sf, Sf),
    "left", "right": (3, Ss, Ss), "focus": (3, Sc, Sc)} uint8, channels first.
    """
    p = get_preset(preset)
    for key in RAW_KEYS.values():
        if key not in raw:
            raise ValueError(f"crop_views needs raw[{key!r}] (keys given: {sorted(raw)})")
    front = _check_image("rgb_front", raw["rgb_front"], p.camera_hw)
    views = {
        "front": centre_crop(resize_shorter(front, p.front_resize), p.front_crop),
        "focus": centre_crop(front, p.focus_crop),
    }
    for view in ("left", "right"):
        img = _check_image(RAW_KEYS[view], raw[RAW_KEYS[view]], p.camera_hw)
        views[view] = centre_crop(resize_shorter(img, p.side_resize), p.side_crop)
    return {v: np.ascontiguousarray(views[v].transpose(2, 0, 1)) for v in VIEWS}


def lidar_bev(points: np.ndarray, preset: str | Preset = "lite", **kwargs) -> np.ndarray:
    """(N, >=3) ego-frame points [m] -> (3, H, W) float32 BEV at the preset's cell size.

    Extra keyword arguments (split_height_m, clip, ...) go to `bev.bev_histogram`.
    """
    p = get_preset(preset)
    return bev_histogram(points, cell_m=p.lidar_cell_m, **kwargs)


def normalize_image(image, mean: tuple[float, ...] = IMAGENET_MEAN, std: tuple[float, ...] = IMAGENET_STD):
    """(..., 3, H, W) uint8 (numpy array or torch tensor) -> float32 (x / 255 - mean) / std.

    Works on one view or a batch; a torch tensor stays a tensor (on its device).
    """
    if image.ndim < 3 or image.shape[-3] != 3:
        raise ValueError(f"normalize_image expects (..., 3, H, W) channels-first RGB; got shape {tuple(image.shape)}")
    if isinstance(image, np.ndarray):
        m = np.asarray(mean, dtype=np.float32)[:, None, None]
        s = np.asarray(std, dtype=np.float32)[:, None, None]
        return ((image.astype(np.float32) / 255.0 - m) / s).astype(np.float32)
    import torch  # only when given a tensor: preprocessing itself doesn't need torch

    m = torch.tensor(mean, dtype=torch.float32, device=image.device)[:, None, None]
    s = torch.tensor(std, dtype=torch.float32, device=image.device)[:, None, None]
    return (image.float() / 255.0 - m) / s


def denormalize_image(image, mean: tuple[float, ...] = IMAGENET_MEAN,
                      std: tuple[float, ...] = IMAGENET_STD) -> np.ndarray:
    """Inverse of `normalize_image` for display: (..., 3, H, W) float -> uint8 numpy (..., 3, H, W)."""
    x = np.asarray(image.detach().cpu() if hasattr(image, "detach") else image, dtype=np.float32)
    m = np.asarray(mean, dtype=np.float32)[:, None, None]
    s = np.asarray(std, dtype=np.float32)[:, None, None]
    return np.clip(np.rint((x * s + m) * 255.0), 0, 255).astype(np.uint8)


def to_model_input(views: dict, mean: tuple[float, ...] = IMAGENET_MEAN,
                   std: tuple[float, ...] = IMAGENET_STD) -> dict:
    """{view: (..., 3, H, W) uint8} -> {view: float32 normalised}; other entries (e.g. a
    'lidar' BEV, already float) pass through unchanged."""
    return {k: (normalize_image(v, mean, std) if k in VIEWS else v) for k, v in views.items()}
