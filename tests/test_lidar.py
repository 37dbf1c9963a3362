"""LiDAR (docs/DESIGN.md section 2): ray casting ranges against boxes, walls, ground and poles; noise."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite.sensors.demo import demo_scene, straight_road_map
from interfuser_lite.sensors.lidar import (
    AZIMUTHS_RAD,
    ELEVATIONS_RAD,
    LIDAR_X_M,
    LIDAR_Z_M,
    N_AZIMUTH,
    N_BEAMS,
    RANGE_M,
    cast,
    sweep,
)
from interfuser_lite.sensors.mesh import build_mesh
from interfuser_lite.world.scene import CAR, ActorState, Building
from interfuser_lite.world.weather import get_weather


def scene_with(actors=(), buildings=(), weather="clear_noon"):
    static = straight_road_map(buildings=False)
    static.buildings = list(buildings)
    sc = demo_scene(weather=weather, actors=list(actors), static=static)
    sc.lights, sc.stop_signs = [], []
    return sc


def cast_scene(sc):
    return cast(build_mesh(sc, get_weather(sc.weather)))


def beam_hitting(z_lo, z_hi, d):
    """Index of a beam whose height at horizontal distance d is inside (z_lo, z_hi)."""
    z = LIDAR_Z_M + d * np.tan(ELEVATIONS_RAD)
    ok = np.flatnonzero((z > z_lo + 0.05) & (z < z_hi - 0.05))
    assert len(ok), "no beam crosses that height band"
    return int(ok[0])


def test_ray_grid():
    assert ELEVATIONS_RAD.shape == (N_BEAMS,) == (32,)
    assert math.degrees(ELEVATIONS_RAD[0]) == pytest.approx(10)
    assert math.degrees(ELEVATIONS_RAD[-1]) == pytest.approx(-30)
    assert N_AZIMUTH == 720 and math.degrees(AZIMUTHS_RAD[1] - AZIMUTHS_RAD[0]) == pytest.approx(0.5)


def test_ground_return_range_for_a_downward_beam():
    dist, _ = cast_scene(scene_with())
    # The lowest beam (-30 deg) meets the ground 2.5 / tan(30 deg) = 4.33 m away in every direction.
    np.testing.assert_allclose(dist[-1], LIDAR_Z_M / math.tan(math.radians(30)), rtol=1e-12)
    # Beams above the horizon see nothing on an empty road.
    assert np.isinf(dist[ELEVATIONS_RAD >= 0]).all()


def test_ray_hits_a_box_at_the_right_range():
    # Ego at world (0, -1.75): a car 20 m ahead in the same lane has its rear face at ego x = 17.75.
    sc = scene_with([ActorState(1, CAR, 20.0, -1.75, 0.0, 0.0, 4.5, 1.9, 1.5, (200, 30, 30))])
    dist, refl = cast_scene(sc)
    d = 17.75 - LIDAR_X_M
    b = beam_hitting(0.0, 1.5, d)
    assert dist[b, 0] == pytest.approx(d, abs=1e-9)       # azimuth 0 = straight ahead
    # 2 deg to the side still hits the rear face: horizontal distance d / cos(2 deg).
    assert dist[b, 4] == pytest.approx(d / math.cos(math.radians(2.0)), abs=1e-9)
    # 10 deg to the side misses the 1.9 m wide car.
    assert dist[b, 20] != pytest.approx(d / math.cos(math.radians(10.0)), abs=0.5)
    assert refl[b, 0] > 0.5
    # A beam passing over the roof does not hit it there.
    over = np.flatnonzero(LIDAR_Z_M + d * np.tan(ELEVATIONS_RAD) > 1.6)
    assert np.all(dist[over, 0] > d + 1e-6)


def test_rotated_box_and_roof_hits():
    # A truck 8 m ahead, 3 m tall: beams going down from 2.5 m hit its roof beyond the rear face.
    sc = scene_with([ActorState(1, "truck", 10.0, -1.75, 0.0, 0.0, 8.0, 2.5, 2.0, (40, 80, 160))])
    dist, _ = cast_scene(sc)
    rear = 6.0 - LIDAR_X_M
    # A steep beam crosses z = 2.0 between the rear face and the front: a roof hit.
    for b in range(N_BEAMS):
        z_rear = LIDAR_Z_M + rear * math.tan(ELEVATIONS_RAD[b])
        t_roof = (2.0 - LIDAR_Z_M) / math.tan(ELEVATIONS_RAD[b]) if ELEVATIONS_RAD[b] < 0 else None
        if z_rear > 2.0 and t_roof is not None and rear < t_roof < rear + 8.0:
            assert dist[b, 0] == pytest.approx(t_roof, abs=1e-9)
            break
    else:
        pytest.fail("no roof-hitting beam found")


def test_wall_and_window_of_rays():
    # A wall across the road 30 m ahead: horizontal distance (30 - 1.3) / cos(azimuth).
    wall = Building(np.array([[30.0, -40.0], [40.0, -40.0], [40.0, 40.0], [30.0, 40.0]]), 10.0)
    dist, _ = cast_scene(scene_with(buildings=[wall]))
    b = beam_hitting(0.0, 10.0, 30.0)
    for col in (0, 20, 700):           # 0, +10, -10 deg
        az = AZIMUTHS_RAD[col]
        assert dist[b, col] == pytest.approx((30.0 - LIDAR_X_M) / math.cos(az), abs=1e-9)
    assert np.isinf(dist[b, 360])      # behind the ego there is nothing


def test_light_pole_is_hit():
    sc = demo_scene(actors=[], static=straight_road_map(buildings=False))
    sc.stop_signs = []
    light = sc.lights[0]
    light.x = 10.0                     # world (10, -4.3): the 0.15 m pole spans ~1 deg, two rays
    dist, _ = cast_scene(sc)
    x, y = light.x - sc.ego.x - LIDAR_X_M, light.y - sc.ego.y
    col = int(round(math.degrees(math.atan2(y, x)) / 0.5)) % N_AZIMUTH
    b = beam_hitting(0.0, 3.0, math.hypot(x, y))
    assert dist[b, col] == pytest.approx(math.hypot(x, y), abs=0.1)


def test_sweep_points_noise_dropout_and_determinism():
    sc = demo_scene()
    pts = sweep(sc, np.random.default_rng(0))
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 4
    rng_m = np.linalg.norm(pts[:, :3] - np.array([LIDAR_X_M, 0.0, LIDAR_Z_M], np.float32), axis=1)
    assert rng_m.max() <= RANGE_M + 0.1
    assert 0.0 <= pts[:, 3].min() and pts[:, 3].max() <= 1.0
    # Ground returns sit on z = 0 up to the 2 cm range noise (times sin(elevation) <= 0.5).
    ground = pts[np.abs(pts[:, 2]) < 0.1]
    assert len(ground) > 5000 and np.abs(ground[:, 2]).std() < 0.02
    np.testing.assert_array_equal(pts, sweep(sc, np.random.default_rng(0)))
    assert not np.array_equal(pts, sweep(sc, np.random.default_rng(1)))
    # Fog drops ~10% more returns than clear weather.
    foggy = sweep(demo_scene("fog"), np.random.default_rng(0))
    assert len(foggy) < 0.95 * len(pts)


def test_empty_world_returns_only_ground():
    sc = scene_with()
    pts = sweep(sc, np.random.default_rng(0))
    assert np.abs(pts[:, 2]).max() < 0.1


def test_actor_overlapping_the_sensor_is_ignored():
    # After a collision an actor box may contain the LiDAR: it must not return 0 m points.
    sc = scene_with([ActorState(1, CAR, 1.3, -1.75, 0.3, 0.0, 4.5, 1.9, 3.0, (200, 30, 30))])
    pts = sweep(sc, np.random.default_rng(0))
    rng_m = np.linalg.norm(pts[:, :3] - np.array([LIDAR_X_M, 0.0, LIDAR_Z_M], np.float32), axis=1)
    assert rng_m.min() > 4.0



@settings(max_examples=15, deadline=None)
@given(st.floats(6.0, 35.0), st.floats(-10.0, 10.0), st.floats(-math.pi, math.pi))
def test_property_box_hits_lie_on_the_box(x, y, yaw):
    # Noise-free casting against one rotated car: every return nearer than the ground's lies on
    # the surface of the box (in its frame: on a side face or the roof, within 1e-6 m).
    sc = scene_with([ActorState(1, CAR, x, y - 1.75, yaw, 0.0, 4.5, 1.9, 1.5, (200, 30, 30))])
    dist, _ = cast_scene(sc)
    ground = np.where(ELEVATIONS_RAD < 0, LIDAR_Z_M / np.tan(-np.minimum(ELEVATIONS_RAD, -1e-9)), np.inf)[:, None]
    beam, col = np.nonzero(dist < ground - 1e-9)
    assert len(beam) > 0
    d = dist[beam, col]
    px = LIDAR_X_M + d * np.cos(AZIMUTHS_RAD[col]) - x
    py = d * np.sin(AZIMUTHS_RAD[col]) - y
    pz = LIDAR_Z_M + d * np.tan(ELEVATIONS_RAD[beam])
    lx = np.cos(yaw) * px + np.sin(yaw) * py
    ly = -np.sin(yaw) * px + np.cos(yaw) * py
    inside = (np.abs(lx) <= 2.25 + 1e-6) & (np.abs(ly) <= 0.95 + 1e-6) & (pz >= -1e-6) & (pz <= 1.5 + 1e-6)
    on_face = (np.abs(np.abs(lx) - 2.25) < 1e-6) | (np.abs(np.abs(ly) - 0.95) < 1e-6) | (np.abs(pz - 1.5) < 1e-6)
    assert inside.all() and on_face.all()
