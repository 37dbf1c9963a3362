"""Cameras (SPEC.md section 2): projection of known points, the focus crop's angle."""
from __future__ import annotations

import math

import numpy as np
import pytest

from interfuser_lite.sensors.camera import RIG, Camera, focus_fov_deg, make_rig


def test_principal_point_front():
    cam = RIG["front"]
    uv, depth = cam.project(np.array([[21.3, 0.0, 2.3]]))  # straight ahead at camera height
    assert uv[0] == pytest.approx([199.5, 149.5]) and depth[0] == pytest.approx(20.0)


def test_point_below_and_left():
    cam = RIG["front"]
    # 10 m in front of the camera, 1 m left, on the ground: left -> smaller u, below -> larger v.
    uv, _ = cam.project(np.array([[11.3, 1.0, 0.0]]))
    f = 200 / math.tan(math.radians(50))
    assert uv[0] == pytest.approx([199.5 - f * 0.1, 149.5 + f * 0.23])


@pytest.mark.parametrize("name,yaw_deg", [("left", 60.0), ("right", -60.0), ("front", 0.0)])
def test_side_cameras_axis_and_fov_edge(name, yaw_deg):
    cam = RIG[name]
    yaw = math.radians(yaw_deg)
    centre = np.array([1.3 + 10 * math.cos(yaw), 10 * math.sin(yaw), 2.3])
    uv, depth = cam.project(centre[None])
    assert uv[0] == pytest.approx([199.5, 149.5]) and depth[0] == pytest.approx(10.0)
    # A point on the left edge of the field of view (yaw + 50 deg) lands on the image's left
    # edge u = -0.5; the right edge (yaw - 50 deg) at u = W - 0.5.
    for sign, u_edge in ((+1, -0.5), (-1, 399.5)):
        a = yaw + sign * math.radians(50)
        p = np.array([[1.3 + 10 * math.cos(a), 10 * math.sin(a), 2.3]])
        uv, depth = cam.project(p)
        assert uv[0, 0] == pytest.approx(u_edge, abs=1e-6)
        assert depth[0] == pytest.approx(10 * math.cos(math.radians(50)))


def test_left_camera_sees_left_side():
    p = np.array([[1.3, 10.0, 1.0]])   # directly left of the camera
    assert RIG["left"].in_image(*RIG["left"].project(p))[0]
    assert not RIG["right"].in_image(*RIG["right"].project(p))[0]
    assert not RIG["front"].in_image(*RIG["front"].project(p))[0]


def test_behind_camera_is_nan():
    uv, depth = RIG["front"].project(np.array([[-5.0, 0.0, 1.0]]))
    assert depth[0] < 0 and np.isnan(uv).all()
    assert not RIG["front"].in_image(uv, depth)[0]


def test_focus_crop_spans_about_21_6_degrees():
    assert focus_fov_deg(RIG["front"], 64) == pytest.approx(21.6, abs=0.1)
    # The paper's 800x600 camera and 128 crop span the same angle.
    assert focus_fov_deg(make_rig(800, 600)["front"], 128) == pytest.approx(21.6, abs=0.1)


def test_bad_points_shape():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        Camera("x", 0.0).project(np.zeros((4, 2)))
