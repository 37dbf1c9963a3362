"""Cameras (docs/DESIGN.md section 2): projection of known points, the focus crop's angle."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite.sensors import SensorRig, render
from interfuser_lite.sensors.camera import RIG, Camera, focus_fov_deg, make_rig
from interfuser_lite.sensors.demo import demo_scene, straight_road_map
from interfuser_lite.world.scene import CAR, GREEN, RED, ActorState, Building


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


# ---------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------
CAR_RGB = (200, 30, 30)


def bare_scene(actors=(), buildings=(), lights=True, weather="clear_noon", light_state=RED, **kw):
    """Straight road without the demo's buildings; the ego at world (0, -1.75), yaw 0."""
    static = straight_road_map(buildings=False)
    static.buildings = list(buildings)
    sc = demo_scene(weather=weather, light_state=light_state, actors=list(actors), static=static, **kw)
    if not lights:
        sc.lights, sc.stop_signs = [], []
    return sc


def car(x, y=-1.75, rgb=CAR_RGB, yaw=0.0, i=1):
    return ActorState(i, CAR, x, y, yaw, 0.0, 4.5, 1.9, 1.5, rgb)


def pixel_box(cam, x0, x1, y0, y1, z0, z1):
    """Projected bounding box (u0, u1, v0, v1) of an ego-frame box's corners."""
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)])
    uv, _ = cam.project(corners)
    return uv[:, 0].min(), uv[:, 0].max(), uv[:, 1].min(), uv[:, 1].max()


def reddish(px):
    px = px.reshape(-1, 3).astype(int)
    return (px[:, 0] > 2.5 * px[:, 1] + 10) & (px[:, 0] > 2.5 * px[:, 2] + 10)


def rear_face_pixels(img, cam, x, y0, y1, z0, z1):
    """Pixels strictly inside the projection of a vertical face x = const (ego frame)."""
    u0, u1, v0, v1 = pixel_box(cam, x, x, y0, y1, z0, z1)
    return img[int(np.ceil(v0)) + 1:int(v1), int(np.ceil(u0)) + 1:int(u1)]


def test_car_ahead_appears_in_the_centre_with_its_colour():
    img = render(bare_scene([car(15.0)], lights=False), RIG["front"])
    assert img.shape == (300, 400, 3) and img.dtype == np.uint8
    # Ego at world y = -1.75 and the car in the same lane: it is straight ahead (ego y = 0).
    u0, u1, v0, v1 = pixel_box(RIG["front"], 12.75, 17.25, -0.95, 0.95, 0.0, 1.5)
    assert 185 < u0 < 199.5 < u1 < 214
    body = rear_face_pixels(img, RIG["front"], 12.75, -0.95, 0.95, 0.0, 0.75)   # the body's rear face
    assert body.size > 0 and reddish(body).all()
    # Outside the car's box nothing is red.
    assert reddish(img[:, :int(u0) - 2]).mean() == 0 and reddish(img[:, int(u1) + 3:]).mean() == 0


def test_each_car_keeps_its_colour():
    blue = (30, 60, 220)
    img = render(bare_scene([car(15.0, rgb=blue)], lights=False), RIG["front"])
    px = rear_face_pixels(img, RIG["front"], 12.75, -0.95, 0.95, 0.0, 0.75).reshape(-1, 3).astype(int)
    assert len(px) and (px[:, 2] > px[:, 0] + 20).all() and (px[:, 2] > px[:, 1] + 20).all()


def test_building_fills_pixels_and_hides_what_is_behind():
    wall = Building(np.array([[30.0, -20.0], [40.0, -20.0], [40.0, 20.0], [30.0, 20.0]]), 12.0, (150, 140, 130))
    sky = render(bare_scene(lights=False), RIG["front"])[100, 200]
    img = render(bare_scene([car(50.0)], [wall], lights=False), RIG["front"])
    centre = img[100, 200].astype(int)   # 8.5 m above the camera at the wall: below its 12 m top
    assert not np.array_equal(centre, sky)
    assert abs(centre[0] - centre[1]) < 30 and abs(centre[1] - centre[2]) < 30  # the grey-brown wall
    assert reddish(img).sum() == 0                                              # the car behind is hidden


def test_car_in_front_of_a_long_wall_is_drawn_over_it():
    # A wall along the road (not across it) whose centre is nearer than the parked car.
    wall = Building(np.array([[5.0, 1.5], [60.0, 1.5], [60.0, 12.0], [5.0, 12.0]]), 10.0, (150, 140, 130))
    parked = car(40.0, y=0.3)   # between the ego and the wall, beside it
    img = render(bare_scene([parked], [wall], lights=False), RIG["front"])
    assert reddish(img).sum() > 20


def lit_pixels(img, state):
    px = img.reshape(-1, 3).astype(int)
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    if state == RED:
        return int(((r > 180) & (g < 110) & (b < 110)).sum())
    return int(((g > 180) & (r < 120) & (b < 170)).sum())


@pytest.mark.parametrize("state", [RED, GREEN])
def test_light_40m_ahead_is_readable_in_the_focus_crop(state):
    from interfuser_lite.preprocess import crop_views

    sc = bare_scene(light_state=state, light_x=40.0)
    sc.stop_signs = []
    img = render(sc, RIG["front"])
    focus = img[118:182, 168:232]
    assert lit_pixels(focus, state) >= 2
    other = GREEN if state == RED else RED
    assert lit_pixels(focus, other) == 0
    # ... while in the 112 x 112 front input the lamp is about one pixel.
    views = crop_views({"rgb_front": img, "rgb_left": img, "rgb_right": img})
    assert lit_pixels(views["front"].transpose(1, 2, 0), state) <= 3


def test_light_seen_from_behind_is_dark():
    sc = bare_scene(light_state=RED, light_x=20.0)
    sc.stop_signs = []
    sc.lights[0].facing_yaw_rad = 0.0        # faces away from the ego
    img = render(sc, RIG["front"])
    assert lit_pixels(img, RED) == 0


def test_stop_sign_shows_a_red_octagon():
    sc = bare_scene(lights=True)
    sc.lights = []
    sc.stop_signs[0].x, sc.stop_signs[0].facing_yaw_rad = 20.0, np.pi   # 20 m ahead, facing the ego
    img = render(sc, RIG["front"])
    assert reddish(img).sum() > 30
    sc.stop_signs[0].facing_yaw_rad = 0.0                              # its grey back
    assert reddish(render(sc, RIG["front"])).sum() == 0


def test_weather_changes_the_image():
    noon = render(demo_scene("clear_noon"), RIG["front"]).astype(float)
    night = render(demo_scene("night"), RIG["front"]).astype(float)
    fog = render(demo_scene("fog"), RIG["front"]).astype(float)
    rain = render(demo_scene("rain"), RIG["front"]).astype(float)
    assert night.mean() < 0.4 * noon.mean()
    # Headlights: the road just ahead is brighter than the road off to the side at night.
    assert night[280, 200].mean() > night[280, 20].mean() + 20
    # Fog: the far field fades to the fog colour (low contrast near the horizon).
    assert fog[140:150].std() < noon[140:150].std()
    assert not np.array_equal(rain, noon)


def test_render_is_deterministic():
    sc = demo_scene("rain")
    a = render(sc, RIG["left"], rng=np.random.default_rng(1))
    b = render(sc, RIG["left"], rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)


def test_object_behind_the_camera_and_very_near_do_not_crash():
    # A car straddling the near plane right in front of the camera, one behind.
    img = render(bare_scene([car(2.6, y=-1.75), car(-10.0, i=2)], lights=False), RIG["front"])
    # Its (clipped) roof fills the bottom of the image: red-tinted glass, not road.
    bottom = img[260:, 150:250].reshape(-1, 3).astype(int)
    assert (bottom[:, 0] > bottom[:, 1] + 20).all()


def test_sensor_rig_outputs_and_determinism():
    sc = demo_scene("rain")
    a, b = SensorRig(seed=7)(sc), SensorRig(seed=7)(sc)
    assert set(a) == {"rgb_front", "rgb_left", "rgb_right", "lidar"}
    for k in ("rgb_front", "rgb_left", "rgb_right"):
        assert a[k].shape == (300, 400, 3) and a[k].dtype == np.uint8
        np.testing.assert_array_equal(a[k], b[k])
    assert a["lidar"].dtype == np.float32 and a["lidar"].shape[1] == 4
    np.testing.assert_array_equal(a["lidar"], b["lidar"])
    with pytest.raises(ValueError, match="Scene"):
        SensorRig()(object())


def test_paper_resolution_rig_feeds_the_paper_preset():
    from interfuser_lite.preprocess import crop_views

    raw = SensorRig(seed=0, width=800, height=600, lidar=False)(demo_scene())
    assert raw["rgb_front"].shape == (600, 800, 3) and "lidar" not in raw
    views = crop_views(raw, "paper")
    assert views["front"].shape == (3, 224, 224) and views["focus"].shape == (3, 128, 128)


def test_car_behind_a_long_building_stays_hidden():
    # A long building beside the road and a car on a street behind it. The car is nearer
    # than the building's centre, so ordering by distance alone would paint it on top.
    block = Building(np.array([[8.0, 3.25], [58.0, 3.25], [58.0, 10.25], [8.0, 10.25]]), 10.0, (150, 140, 130))
    hidden = car(30.0, y=13.25, yaw=0.0)          # ego frame (30, 15): behind the block's near walls
    uv, depth = RIG["front"].project(np.array([[30.0, 15.0, 0.75]]))
    assert RIG["front"].in_image(uv, depth)[0]   # it would be in view without the block
    img = render(bare_scene([hidden], [block], lights=False), RIG["front"])
    assert reddish(img).sum() == 0
    img = render(bare_scene([hidden], [], lights=False), RIG["front"])
    assert reddish(img).sum() > 10


def test_every_weather_preset_renders_its_own_look():
    from interfuser_lite.world.weather import WEATHERS

    images = {name: render(demo_scene(name), RIG["front"]) for name in WEATHERS}
    assert len(WEATHERS) >= 8
    for name, img in images.items():
        assert img.shape == (300, 400, 3) and img.dtype == np.uint8, name
    names = list(images)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert np.abs(images[a].astype(int) - images[b].astype(int)).mean() > 2.0, (a, b)



@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["front", "left", "right"]), st.floats(0.5, 60.0), st.floats(-1.0, 1.0), st.floats(-0.7, 0.7))
def test_property_projection_inverts_along_the_ray(name, depth, a, b):
    # A point at `depth` in front of the camera with lateral/vertical slopes a, b (inside the FOV):
    # its pixel, pushed back through the pinhole at the same depth, gives the point again.
    cam = RIG[name]
    th = math.tan(math.radians(50))
    left, up = a * th * depth, b * th * 0.75 * depth
    c, s = math.cos(cam.yaw_rad), math.sin(cam.yaw_rad)
    p = np.array([[cam.x_m + c * depth - s * left, cam.y_m + s * depth + c * left, cam.z_m + up]])
    uv, d = cam.project(p)
    assert d[0] == pytest.approx(depth)
    if abs(a) < 0.99 and abs(b) < 0.99:
        assert cam.in_image(uv, d)[0]
    back_left = (cam.cx - uv[0, 0]) / cam.fx * depth
    back_up = (cam.cy - uv[0, 1]) / cam.fx * depth
    assert back_left == pytest.approx(left, abs=1e-9) and back_up == pytest.approx(up, abs=1e-9)
