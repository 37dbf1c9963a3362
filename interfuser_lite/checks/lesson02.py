"""Checks for lesson 02, cameras and the focus view.

References: `interfuser_lite.sensors.camera` (projection) and `interfuser_lite.preprocess`
(resize, centre crop, the focus crop).

    from interfuser_lite.checks.lesson02 import check, hint, solution
    check.project_points(project_points)
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from interfuser_lite import preprocess
from interfuser_lite.checks._core import Diagnosis, Lesson, call, expect, expect_array, expect_type
from interfuser_lite.sensors.camera import Camera, make_rig

lesson = Lesson(2)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

PIXEL_ATOL = 1e-3  # [px] projection tolerance: float rounding only (half a pixel is a real mistake)


def _scene_points(seed: int, n: int = 400) -> np.ndarray:
    """Seeded ego-frame points all around the car (some behind each camera, some exactly on its axis)."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-math.pi, math.pi, n)
    dist = rng.uniform(2.0, 60.0, n)
    pts = np.stack([dist * np.cos(angle), dist * np.sin(angle), rng.uniform(-0.5, 6.0, n)], axis=1)
    on_left_axis = [1.3 + 5 * math.cos(math.radians(60)), 5 * math.sin(math.radians(60)), 2.3]
    # on the front axis, ground ahead, on the left axis, behind, at the lens
    pts[:5] = [[20.0, 0.0, 2.3], [10.0, 0.0, 0.0], on_left_axis, [-10.0, 0.0, 1.0], [1.3, 0.0, 2.3]]
    return pts


def _smooth_image(seed: int, h: int = 300, w: int = 400) -> np.ndarray:
    """A seeded RGB test picture: gradients plus a few filled shapes (like a rendered frame)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([(xx * 255 // (w - 1)), (yy * 255 // (h - 1)), ((xx + yy) * 3) % 256], axis=-1).astype(np.uint8)
    for _ in range(8):
        x0, y0 = int(rng.integers(0, w - 40)), int(rng.integers(0, h - 40))
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        cv2.rectangle(img, (x0, y0), (x0 + int(rng.integers(5, 60)), y0 + int(rng.integers(5, 60))), colour, -1)
    return img


def _expect_projection(got, cam: Camera, pts: np.ndarray, what: str, variants: dict[str, np.ndarray]) -> None:
    want_uv, want_depth = cam.project(pts)
    expect_type(got, tuple, what, "Return two arrays: `return uv, depth`.")
    expect(len(got) == 2, "wrong_type", f"{what} should return two arrays (uv, depth), got {len(got)} values.")
    uv, depth = got
    diagnoses = [Diagnosis(msg, variant=v) for msg, v in variants.items()]
    diagnoses.append(Diagnosis("points behind the camera (depth <= 0) must get NaN pixels: they are not in the "
                               "picture, and dividing by a negative depth would put them there mirrored.",
                               predicate=lambda g: bool(np.isfinite(np.asarray(g)[want_depth <= 0]).any())))
    expect_array(uv, want_uv, f"uv of {what}", atol=PIXEL_ATOL, dtype="f", axes=("point", "u/v column"),
                 diagnoses=diagnoses)
    axis_msg = ("depth is measured along the camera's own optical axis: its forward coordinate after moving "
                "and rotating into the camera frame, not the ego's x.")
    p = np.asarray(pts, dtype=np.float64)
    depth_diag = [Diagnosis("depth is the distance along the camera's optical axis (its forward coordinate), "
                            "not the straight-line distance.", variant=np.linalg.norm(cam.to_camera(pts), axis=1)),
                  Diagnosis("depth keeps its number for every point (negative behind the camera): only uv gets NaN.",
                            predicate=lambda g: bool(np.isnan(np.asarray(g, dtype=np.float64)).any())),
                  Diagnosis(axis_msg, variant=p[:, 0] - cam.x_m if cam.yaw_rad != 0 else None),
                  Diagnosis(axis_msg, variant=p[:, 0])]
    expect_array(depth, want_depth, f"depth of {what}", atol=1e-6, dtype="f", axes=("point",), diagnoses=depth_diag)


def _uv_variant(cam: Camera, pts: np.ndarray, *, yaw_sign: float = -1.0, u_sign: float = -1.0,
                v_sign: float = -1.0, mount: bool = True, fx: float | None = None, fy: float | None = None,
                centre_offset: float = 0.0) -> np.ndarray:
    """uv as a known mistake computes it (for diagnoses); fy defaults to fx (square pixels)."""
    p = np.asarray(pts, dtype=np.float64)
    dx, dy, dz = (p[:, 0] - cam.x_m, p[:, 1] - cam.y_m, p[:, 2] - cam.z_m) if mount else (p[:, 0], p[:, 1], p[:, 2])
    c, s = math.cos(cam.yaw_rad), math.sin(-yaw_sign * cam.yaw_rad)
    fwd, left = c * dx + s * dy, -s * dx + c * dy
    f = cam.fx if fx is None else fx
    f_v = f if fy is None else fy
    out = np.full((len(p), 2), np.nan)
    ok = fwd > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        out[ok, 0] = cam.cx + centre_offset + u_sign * f * left[ok] / fwd[ok]
        out[ok, 1] = cam.cy + centre_offset + v_sign * f_v * dz[ok] / fwd[ok]
    return out


# ---------------------------------------------------------------- task 1
@lesson.exercise(
    "project_points", task=1,
    hints=[
        "First move the points into the camera's frame: subtract the camera position (x_m, y_m, z_m), then rotate "
        "by MINUS the camera's yaw: forward = cos(yaw) dx + sin(yaw) dy, left = -sin(yaw) dx + cos(yaw) dy, up = dz.",
        "The focal length in pixels is fx = (width / 2) / tan(fov / 2) (fov in radians!); the principal point is "
        "cx = (width - 1) / 2, cy = (height - 1) / 2.",
        "u = cx - fx * left / forward (left is towards smaller u), v = cy - fy * up / forward with fy = fx; "
        "set uv to NaN where forward <= 0 (np.full((N, 2), np.nan), then fill the rows in front).",
    ],
    success="Any 3D point - a traffic light, a waypoint, a detected car - can now be drawn in any of the three "
            "views; that is how later lessons overlay predictions and attention on the camera images.",
    reference=Camera.project,
)
def _check_project(fn):
    rig = make_rig()
    for seed, name in ((0, "front"), (1, "left"), (2, "right")):
        cam = rig[name]
        pts = _scene_points(seed)
        what = f'project_points(points, RIG["{name}"])'
        got = call(fn, pts, cam, what=what, quiet_numpy=True)   # a test point sits at the lens: depth 0
        variants = {
            "the rotation has the wrong sign: to go from the ego frame into the camera's, rotate by minus its "
            "yaw (the left camera, yaw +60 deg, must see what is on the left).": _uv_variant(cam, pts, yaw_sign=+1.0),
            "your image is mirrored left-right: y points left, so points on the left have SMALLER u "
            "(u = cx - fx * left / forward).": _uv_variant(cam, pts, u_sign=+1.0),
            "your image is upside down: z points up but v (the row) grows downwards, so v = cy - fy * up / forward.":
                _uv_variant(cam, pts, v_sign=+1.0),
            "did you forget the camera's mount position? Subtract (x_m, y_m, z_m) = (1.3, 0, 2.3) m before rotating.":
                _uv_variant(cam, pts, mount=False),
            "check the focal length: fx = (width / 2) / tan(fov / 2), with the HALF field of view in radians.":
                _uv_variant(cam, pts, fx=0.5 * cam.width / math.tan(math.radians(cam.fov_deg))),
            "your uv are half a pixel off: pixel centres are at integers, so the principal point is "
            "((width - 1) / 2, (height - 1) / 2), not (width / 2, height / 2).":
                _uv_variant(cam, pts, centre_offset=0.5),
            "math.tan takes radians: convert the field of view, math.tan(math.radians(fov_deg) / 2).":
                _uv_variant(cam, pts, fx=0.5 * cam.width / math.tan(cam.fov_deg / 2)),
            "fy = fx: the pixels are square and fov_deg is the HORIZONTAL field of view, so no second focal "
            "length comes from the height.": _uv_variant(cam, pts, fy=0.5 * cam.height / math.tan(
                math.radians(cam.fov_deg) / 2)),
        }
        _expect_projection(got, cam, pts, what, variants)
    # Invariant: moving a point twice as far from the lens along its ray keeps its pixel and doubles its depth.
    cam = rig["left"]
    pts = _scene_points(3, 50)
    lens = np.array([cam.x_m, cam.y_m, cam.z_m])
    far = lens + 2.0 * (pts - lens)
    (uv1, d1), (uv2, d2) = (call(fn, p, cam, what='project_points(points, RIG["left"])', quiet_numpy=True)
                            for p in (pts, far))
    ok = np.asarray(d1) > 0
    expect(np.allclose(np.asarray(uv1)[ok], np.asarray(uv2)[ok], atol=PIXEL_ATOL)
           and np.allclose(np.asarray(d2)[ok], 2 * np.asarray(d1)[ok], atol=1e-6), "wrong_values",
           "a point twice as far from the lens along the same ray must land on the same pixel with twice the "
           "depth: divide by the depth (forward), not by a constant or the distance.")


# ---------------------------------------------------------------- task 2
@lesson.exercise(
    "resize_shorter", task=2,
    hints=[
        "scale = shorter / min(h, w); the new size is (round(w * scale), round(h * scale)) with the shorter side "
        "exactly `shorter`.",
        "cv2.resize takes the size as (width, height) - columns first - and the method as "
        "interpolation=cv2.INTER_AREA (the right filter when shrinking).",
    ],
    success="Shrinking the whole view keeps its full field of view at a resolution the backbone can afford: "
            "the front input sees everything the camera sees, at 0.43x the detail.",
    reference=preprocess.resize_shorter,
)
def _check_resize(fn):
    for seed, shape, shorter in ((3, (300, 400), 128), (4, (300, 400), 80), (5, (400, 300), 100)):
        img = _smooth_image(seed, *shape)
        want = preprocess.resize_shorter(img, shorter)
        what = f"resize_shorter(image of shape {img.shape}, {shorter})"
        got = call(fn, img, shorter, what=what)
        size = (want.shape[1], want.shape[0])  # cv2 takes (width, height)
        diagnoses = [
            Diagnosis("the picture is squashed: keep the aspect ratio, only the SHORTER side becomes `shorter`.",
                      predicate=lambda g, s=shorter: np.shape(g)[:2] == (s, s)),
            Diagnosis("height and width are swapped: cv2.resize wants the size as (width, height).",
                      predicate=lambda g, t=want.shape: np.shape(g)[:2] == (t[1], t[0])),
            Diagnosis("the LONGER side became `shorter`: scale = shorter / min(h, w), so the shorter side is the "
                      "one that ends at `shorter` pixels.",
                      predicate=lambda g, s=shorter: max(np.shape(g)[:2]) == s and min(np.shape(g)[:2]) < s),
            Diagnosis("the longer side is one pixel short: int() truncates, round(w * scale) rounds to the nearest "
                      "pixel.", predicate=lambda g, s=shorter, h=shape[0], w=shape[1]: tuple(np.shape(g)[:2]) == (
                          int(h * s / min(h, w)), int(w * s / min(h, w))) != want.shape[:2]),
            Diagnosis("use interpolation=cv2.INTER_AREA: the default (bilinear) skips pixels when shrinking "
                      "and aliases.",
                      variant=cv2.resize(img, size, interpolation=cv2.INTER_LINEAR), atol=0.5),
            Diagnosis("use interpolation=cv2.INTER_AREA (averaging), not nearest-neighbour.",
                      variant=cv2.resize(img, size, interpolation=cv2.INTER_NEAREST), atol=0.5),
        ]
        expect_array(got, want, what, atol=0, dtype=np.uint8, axes=("row", "column", "channel"), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 3
@lesson.exercise(
    "centre_crop", task=3,
    hints=[
        "The crop starts at top = (h - side) // 2 and left = (w - side) // 2 (integer division).",
        "image[top:top + side, left:left + side] - and raise ValueError when side is larger than h or w.",
    ],
    success="A centre crop keeps the middle of the view, where the road ahead is, and gives every view the "
            "square shape the backbone's token grid expects.",
    reference=preprocess.centre_crop,
)
def _check_crop(fn):
    cases = ((6, (128, 171, 3), 112), (7, (80, 107, 3), 64), (8, (300, 400, 3), 64), (9, (101, 90, 3), 33))
    for seed, shape, side in cases:
        img = _smooth_image(seed, *shape[:2])
        want = preprocess.centre_crop(img, side)
        what = f"centre_crop(image of shape {img.shape}, {side})"
        got = call(fn, img, side, what=what)
        h, w = img.shape[:2]
        top, left = (h - side) // 2, (w - side) // 2
        diagnoses = [
            Diagnosis("that is the top-left corner: a centre crop starts at ((h - side) // 2, (w - side) // 2).",
                      variant=img[:side, :side]),
            Diagnosis("rows and columns are swapped: the image is (height, width, 3), so slice rows first.",
                      variant=img[(w - side) // 2:(w - side) // 2 + side, (h - side) // 2:(h - side) // 2 + side]
                      if max(h, w) - side < min(h, w) else None),
            Diagnosis("the column offset comes from the width: left = (w - side) // 2 (the rows use h).",
                      variant=img[top:top + side, (h - side) // 2:(h - side) // 2 + side]
                      if h != w and 0 <= (h - side) // 2 <= w - side else None),
            Diagnosis("the slice ends at top + side and left + side (start + length), not at side.",
                      predicate=lambda g: np.shape(g)[:2] == (side - top, side - left) and (top, left) != (0, 0)),
            Diagnosis("off by one pixel: round the start down, top = (h - side) // 2.",
                      predicate=lambda g: any(np.shape(g) == want.shape and np.array_equal(
                          g, img[top + a:top + a + side, left + b:left + b + side])
                          for a in (0, 1) for b in (0, 1) if (a, b) != (0, 0)
                          and top + a + side <= h and left + b + side <= w)),
        ]
        expect_array(got, want, what, atol=0, dtype=np.uint8, axes=("row", "column", "channel"), diagnoses=diagnoses)
    # Bad input must say what is wrong: numpy slicing would silently return a smaller array.
    small = _smooth_image(10, 50, 60)

    def too_big() -> str:
        try:
            fn(small, 64)
        except ValueError:
            return "ValueError"
        return "no error"

    outcome = call(too_big, what="centre_crop(a 50x60 image, 64)")
    expect(outcome == "ValueError", "wrong_values",
           "centre_crop(a 50x60 image, 64) returned instead of raising ValueError: a 64-pixel crop does not fit.\n"
           "Likely mistake: no test that the crop fits: raise ValueError when side > h or side > w (numpy "
           "slicing would silently return a smaller array).")


# ---------------------------------------------------------------- task 4
@lesson.exercise(
    "focus_view", task=4,
    hints=[
        "The focus view is a centre crop of the RAW front image, with no resizing at all.",
        "Reuse your centre_crop: focus_view(front_rgb, crop_px) = centre_crop(front_rgb, crop_px).",
    ],
    success="The focus view keeps the raw pixels of the centre ~22 deg: a traffic light across the junction covers "
            "2.3x more pixels (5.5x the area) than in the front input - the paper's answer to distant lights.",
    reference=preprocess.crop_views,
)
def _check_focus(fn):
    for seed, crop in ((11, 64), (12, 128), (13, 40)):
        front = _smooth_image(seed)
        want = preprocess.centre_crop(front, crop)
        what = f"focus_view(front image of shape {front.shape}, {crop})"
        got = call(fn, front, crop, what=what)
        diagnoses = [
            Diagnosis("you resized the image first: the focus view is cut from the RAW front image, without scaling "
                      "(that is the point: full resolution for distant things).",
                      variant=preprocess.centre_crop(preprocess.resize_shorter(front, 128), crop)
                      if crop <= 128 else None),
            Diagnosis("that is the top-left corner: the focus view is the CENTRE of the front image.",
                      variant=front[:crop, :crop]),
            Diagnosis(f"use the crop_px argument (this case asks for {crop} px), not a fixed size.",
                      predicate=lambda g: np.shape(g) != want.shape and np.shape(g)[:2] in ((64, 64), (128, 128))),
            Diagnosis("you resized the whole front image to the crop size: crop, do not scale.",
                      predicate=lambda g: np.shape(g) == want.shape and np.array_equal(
                          g, cv2.resize(front, (crop, crop), interpolation=cv2.INTER_AREA))),
        ]
        expect_array(got, want, what, atol=0, dtype=np.uint8, axes=("row", "column", "channel"), diagnoses=diagnoses)
    # The preset's own focus crop is what the model sees.
    raw = {k: _smooth_image(14 + i) for i, k in enumerate(("rgb_front", "rgb_left", "rgb_right"))}
    got = call(fn, raw["rgb_front"], preprocess.PRESETS["lite"].focus_crop, what="focus_view(front, 64)")
    expect(np.array_equal(np.asarray(got).transpose(2, 0, 1), preprocess.crop_views(raw)["focus"]), "wrong_values",
           "focus_view(front, 64) differs from the model's focus input (preprocess.crop_views(raw)['focus']).")
