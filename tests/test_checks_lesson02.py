"""Lesson 02's checks (interfuser_lite.checks.lesson02) are tested like code.

Each test below feeds a check one mistake a learner is likely to make and asserts the outcome and
the "Likely mistake: ..." line that names it (the table of docs/CHECKS.md lists them). CASES holds
the references and the wrong answers that need no diagnosis; the generic tests of
tests/test_checks.py run them (the reference passes, the stub is "not attempted").
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from check_diagnosis import assert_diagnosed

from interfuser_lite import preprocess
from interfuser_lite.checks import lesson02

check = lesson02.check


# ---------------------------------------------------------------- task 1: project_points
def _project_reference(points, camera):
    return camera.project(points)


def _project(kind: str):
    """project_points as the notebook writes it, with the mistake `kind`."""
    def project_points(points_ego, camera):
        p = np.asarray(points_ego, dtype=np.float64)
        yaw = -camera.yaw_rad if kind == "yaw_sign" else camera.yaw_rad
        mount = np.zeros(3) if kind == "no_mount" else np.array([camera.x_m, camera.y_m, camera.z_m])
        dx, dy, dz = (p - mount).T
        fwd = math.cos(yaw) * dx + math.sin(yaw) * dy
        left = -math.sin(yaw) * dx + math.cos(yaw) * dy
        half_fov = {"full_fov": math.radians(camera.fov_deg), "degrees": camera.fov_deg / 2}.get(
            kind, math.radians(camera.fov_deg) / 2)
        fx = 0.5 * camera.width / math.tan(half_fov)
        fy = 0.5 * camera.height / math.tan(half_fov) if kind == "fy_from_height" else fx
        cx, cy = (camera.width / 2, camera.height / 2) if kind == "half_pixel" else (camera.cx, camera.cy)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cx + fx * left / fwd if kind == "mirrored" else cx - fx * left / fwd
            v = cy + fy * dz / fwd if kind == "upside_down" else cy - fy * dz / fwd
        uv = np.stack([u, v], 1)
        if kind != "no_nan":
            uv[fwd <= 0] = np.nan
        depth = {"euclidean": np.sqrt(fwd ** 2 + left ** 2 + dz ** 2), "unrotated": dx}.get(kind, fwd)
        if kind == "depth_nan":
            depth = np.where(fwd > 0, fwd, np.nan)
        if kind == "uv_only":
            return uv
        return uv, depth
    return project_points


def test_project_points_rotation_sign():
    assert_diagnosed(check.project_points(_project("yaw_sign")), "wrong_values", "rotation has the wrong sign")


def test_project_points_mirrored_left_right():
    assert_diagnosed(check.project_points(_project("mirrored")), "wrong_values", "mirrored left-right")


def test_project_points_upside_down():
    assert_diagnosed(check.project_points(_project("upside_down")), "wrong_values", "upside down")


def test_project_points_mount_position_forgotten():
    assert_diagnosed(check.project_points(_project("no_mount")), "wrong_values", "mount position")


def test_project_points_full_field_of_view():
    assert_diagnosed(check.project_points(_project("full_fov")), "wrong_values", "HALF field of view")


def test_project_points_tan_of_degrees():
    assert_diagnosed(check.project_points(_project("degrees")), "wrong_values", "math.tan takes radians")


def test_project_points_fy_from_the_height():
    assert_diagnosed(check.project_points(_project("fy_from_height")), "wrong_values", "fy = fx")


def test_project_points_principal_point_half_a_pixel_off():
    assert_diagnosed(check.project_points(_project("half_pixel")), "wrong_values", "half a pixel")


def test_project_points_points_behind_kept():
    assert_diagnosed(check.project_points(_project("no_nan")), "wrong_values", "must get NaN")


def test_project_points_depth_straight_line():
    assert_diagnosed(check.project_points(_project("euclidean")), "wrong_values", "along the camera's optical axis")


def test_project_points_depth_before_the_rotation():
    assert_diagnosed(check.project_points(_project("unrotated")), "wrong_values", "own optical axis")


def test_project_points_depth_nan_behind():
    assert_diagnosed(check.project_points(_project("depth_nan")), "wrong_values", "only uv gets NaN")


# ---------------------------------------------------------------- task 2: resize_shorter
def _resize(kind: str):
    def resize_shorter(image, shorter):
        h, w = image.shape[:2]
        scale = shorter / (max(h, w) if kind == "longer" else min(h, w))
        size = (int(w * scale), int(h * scale)) if kind == "int" else (int(round(w * scale)), int(round(h * scale)))
        interpolation = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}.get(kind, cv2.INTER_AREA)
        if kind == "squashed":
            size = (shorter, shorter)
        return cv2.resize(image, size[::-1] if kind == "swapped" else size, interpolation=interpolation)
    return resize_shorter


def test_resize_shorter_squashed_to_a_square():
    assert_diagnosed(check.resize_shorter(_resize("squashed")), "wrong_shape", "squashed")


def test_resize_shorter_size_as_height_width():
    assert_diagnosed(check.resize_shorter(_resize("swapped")), "wrong_shape", "(width, height)")


def test_resize_shorter_longer_side_scaled():
    assert_diagnosed(check.resize_shorter(_resize("longer")), "wrong_shape", "LONGER side became")


def test_resize_shorter_int_truncates():
    assert_diagnosed(check.resize_shorter(_resize("int")), "wrong_shape", "int() truncates")


def test_resize_shorter_bilinear():
    assert_diagnosed(check.resize_shorter(_resize("linear")), "wrong_values", "INTER_AREA")


def test_resize_shorter_nearest():
    assert_diagnosed(check.resize_shorter(_resize("nearest")), "wrong_values", "nearest-neighbour")


# ---------------------------------------------------------------- task 3: centre_crop
def _crop(kind: str):
    def centre_crop(image, side):
        h, w = image.shape[:2]
        if kind != "no_value_error" and (side > h or side > w):
            raise ValueError(f"cannot centre-crop {side} from {h}x{w}")
        top, left = (h - side) // 2, ((h if kind == "left_from_h" else w) - side) // 2
        if kind == "ceil":
            top, left = -(-(h - side) // 2), -(-(w - side) // 2)
        if kind == "top_left":
            top, left = 0, 0
        if kind == "no_value_error":
            top, left = max(0, top), max(0, left)
        if kind == "slice_end":
            return image[top:side, left:side]
        return image[top:top + side, left:left + side]
    return centre_crop


def test_centre_crop_top_left_corner():
    assert_diagnosed(check.centre_crop(_crop("top_left")), "wrong_values", "top-left corner")


def test_centre_crop_rounded_up():
    assert_diagnosed(check.centre_crop(_crop("ceil")), "wrong_values", "off by one pixel")


def test_centre_crop_column_offset_from_the_height():
    assert_diagnosed(check.centre_crop(_crop("left_from_h")), "wrong_values", "column offset comes from the width")


def test_centre_crop_slice_ends_at_side():
    assert_diagnosed(check.centre_crop(_crop("slice_end")), "wrong_shape", "start + length")


def test_centre_crop_no_value_error():
    assert_diagnosed(check.centre_crop(_crop("no_value_error")), "wrong_values", "raise ValueError when side > h")


# ---------------------------------------------------------------- task 4: focus_view
def _focus(kind: str):
    def focus_view(front_rgb, crop_px=64):
        if kind == "resized_first":
            return preprocess.centre_crop(preprocess.resize_shorter(front_rgb, 128), crop_px)
        if kind == "top_left":
            return front_rgb[:crop_px, :crop_px]
        if kind == "squashed":
            return cv2.resize(front_rgb, (crop_px, crop_px), interpolation=cv2.INTER_AREA)
        if kind == "fixed_size":
            return preprocess.centre_crop(front_rgb, 64)
        raise AssertionError(kind)
    return focus_view


def test_focus_view_resized_before_cropping():
    assert_diagnosed(check.focus_view(_focus("resized_first")), "wrong_values", "RAW front image")


def test_focus_view_top_left_corner():
    assert_diagnosed(check.focus_view(_focus("top_left")), "wrong_values", "CENTRE of the front image")


def test_focus_view_scaled_not_cropped():
    assert_diagnosed(check.focus_view(_focus("squashed")), "wrong_values", "crop, do not scale")


def test_focus_view_fixed_crop_size():
    assert_diagnosed(check.focus_view(_focus("fixed_size")), "wrong_shape", "use the crop_px argument")


CASES = {
    "project_points": (_project_reference, [
        (_project("uv_only"), "wrong_type", "Return two arrays"),
    ]),
    "resize_shorter": (preprocess.resize_shorter, []),
    "centre_crop": (preprocess.centre_crop, []),
    "focus_view": (preprocess.centre_crop, []),
}
