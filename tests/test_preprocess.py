"""Preprocessing (docs/DESIGN.md section 2): view shapes for both presets, focus = raw centre crop."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.preprocess import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    PRESETS,
    centre_crop,
    crop_views,
    denormalize_image,
    lidar_bev,
    normalize_image,
    to_model_input,
)


def raw_images(h, w, seed=0):
    rng = np.random.default_rng(seed)
    return {k: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for k in ("rgb_front", "rgb_left", "rgb_right")}


@pytest.mark.parametrize("name,sizes", [("lite", (112, 64, 64)), ("paper", (224, 128, 128))])
def test_view_shapes(name, sizes):
    p = PRESETS[name]
    views = crop_views(raw_images(*p.camera_hw), name)
    front, side, focus = sizes
    assert views["front"].shape == (3, front, front)
    assert views["left"].shape == views["right"].shape == (3, side, side)
    assert views["focus"].shape == (3, focus, focus)
    assert all(v.dtype == np.uint8 for v in views.values())
    bev = lidar_bev(np.array([[5.0, 0.0, 0.0, 1.0]], np.float32), name)
    assert bev.shape == (3, front, front)


def test_focus_is_raw_centre_crop():
    raw = raw_images(300, 400)
    views = crop_views(raw)
    expected = raw["rgb_front"][118:182, 168:232].transpose(2, 0, 1)
    np.testing.assert_array_equal(views["focus"], expected)


def test_front_is_resized_then_cropped():
    # A horizontal ramp: after resizing 400 -> 171 wide and cropping the centre 112, the crop
    # spans the raw columns ~ [200 - 112/2 * 400/171, 200 + ...] = [69, 331].
    ramp = np.tile(np.linspace(0, 255, 400).astype(np.uint8)[None, :, None], (300, 1, 3))
    raw = {"rgb_front": ramp, "rgb_left": ramp, "rgb_right": ramp}
    v = crop_views(raw)["front"]
    assert abs(int(v[0, 50, 0]) - 69 * 255 / 399) < 3 and abs(int(v[0, 50, -1]) - 331 * 255 / 399) < 3
    # Side views: 400x300 -> 107x80, centre 64 -> raw columns ~ [80, 320].
    s = crop_views(raw)["left"]
    assert abs(int(s[0, 30, 0]) - 80 * 255 / 399) < 4


def test_wrong_shapes_are_clear():
    raw = raw_images(300, 400)
    with pytest.raises(ValueError, match=r"rgb_front: expected a \(600, 800, 3\).*got shape \(300, 400, 3\)"):
        crop_views(raw, "paper")
    bad = dict(raw, rgb_left=raw["rgb_left"][..., 0])
    with pytest.raises(ValueError, match="rgb_left"):
        crop_views(bad)
    with pytest.raises(ValueError, match="rgb_right"):
        crop_views({k: v for k, v in raw.items() if k != "rgb_right"})
    with pytest.raises(ValueError, match="unknown preset"):
        crop_views(raw, "huge")
    with pytest.raises(ValueError, match="dtype"):
        crop_views(dict(raw, rgb_front=raw["rgb_front"].astype(np.float32)))


def test_normalisation_numpy_and_torch():
    import torch

    views = crop_views(raw_images(300, 400))
    x = to_model_input(views)
    assert x["front"].dtype == np.float32 and x["front"].shape == (3, 112, 112)
    grey = np.full((3, 2, 2), 255 * 0.485, np.float32).round().astype(np.uint8)
    assert abs(normalize_image(grey)[0, 0, 0]) < 0.01
    white = np.full((3, 1, 1), 255, np.uint8)
    assert normalize_image(white)[:, 0, 0] == pytest.approx([(1 - m) / s for m, s in zip(IMAGENET_MEAN, IMAGENET_STD)])
    t = normalize_image(torch.from_numpy(views["front"][None]))
    np.testing.assert_allclose(t[0].numpy(), x["front"], atol=1e-6)
    np.testing.assert_array_equal(denormalize_image(x["front"]), views["front"])
    with pytest.raises(ValueError, match="channels-first"):
        normalize_image(np.zeros((112, 112, 3), np.uint8))


def test_centre_crop_too_big():
    with pytest.raises(ValueError, match="cannot centre-crop"):
        centre_crop(np.zeros((10, 10, 3)), 11)
