"""Tracking and forecasting (tracker.py): association, moving-average velocity, forecasts."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.driving.decode import KIND_VEHICLE, Detections
from interfuser_lite.driving.tracker import Tracker
from interfuser_lite.world.geometry import world_to_ego


def dets_from_world(points_world, ego_xy, ego_yaw, heading_world=0.0, speed=0.0) -> Detections:
    p = np.atleast_2d(np.asarray(points_world, dtype=float))
    e = world_to_ego(p, ego_xy, ego_yaw)
    n = len(p)
    return Detections(
        x=e[:, 0], y=e[:, 1], heading=np.full(n, heading_world - ego_yaw), half_length=np.full(n, 2.25),
        half_width=np.full(n, 0.95), speed=np.full(n, speed), prob=np.ones(n),
        kind=np.full(n, KIND_VEHICLE), row=np.zeros(n, int), col=np.zeros(n, int),
    )


def test_constant_velocity_track_from_a_moving_ego():
    trk = Tracker()
    v_obj = np.array([3.0, -1.0])
    for k in range(8):
        t = 0.1 * k
        ego_xy, ego_yaw = np.array([5.0 * t, 1.0 * t]), 0.2 + 0.1 * t  # the ego moves and turns
        obj = np.array([[20.0, 5.0]]) + v_obj * t
        other = np.array([[0.0, 30.0]])  # a parked car
        trk.update(dets_from_world(np.vstack([obj, other]), ego_xy, ego_yaw), ego_xy, ego_yaw, t)
    assert len(trk.tracks) == 2
    fc = trk.forecast((0.5, 1.0, 2.0))
    moving = int(np.argmin(np.linalg.norm(fc.now[:, :2] - (np.array([20.0, 5.0]) + v_obj * 0.7), axis=1)))
    np.testing.assert_allclose(fc.velocities[moving], v_obj, atol=1e-9)
    np.testing.assert_allclose(fc.velocities[1 - moving], [0.0, 0.0], atol=1e-9)
    expected_2s = np.array([20.0, 5.0]) + v_obj * (0.7 + 2.0)
    np.testing.assert_allclose(fc.at(2.0)[moving, :2], expected_2s, atol=1e-9)


def test_association_survives_a_gap_and_keeps_its_id():
    trk = Tracker(max_missed=3)
    v = np.array([5.0, 0.0])
    ids = []
    for k in range(10):
        t = 0.1 * k
        if k in (4, 5):  # occluded for two frames
            trk.update(dets_from_world(np.zeros((0, 2)), np.zeros(2), 0.0), np.zeros(2), 0.0, t)
            continue
        trk.update(dets_from_world([[10.0, 0.0] + v * t], np.zeros(2), 0.0), np.zeros(2), 0.0, t)
        ids.append(trk.tracks[0].track_id)
    assert len(trk.tracks) == 1 and len(set(ids)) == 1
    np.testing.assert_allclose(trk.tracks[0].velocity(), v, atol=1e-9)


def test_tracks_age_out_and_gate_rejects_far_jumps():
    trk = Tracker(gate_m=2.0, max_missed=2)
    trk.update(dets_from_world([[10.0, 0.0]], np.zeros(2), 0.0), np.zeros(2), 0.0, 0.0)
    trk.update(dets_from_world([[13.0, 0.0]], np.zeros(2), 0.0), np.zeros(2), 0.0, 0.1)  # 3 m jump: new track
    assert sorted(t.track_id for t in trk.tracks) == [0, 1]
    for k in range(2, 6):
        trk.update(dets_from_world(np.zeros((0, 2)), np.zeros(2), 0.0), np.zeros(2), 0.0, 0.1 * k)
    assert trk.tracks == []


def test_greedy_association_takes_the_nearest_pairs_first():
    trk = Tracker()
    trk.update(dets_from_world([[0.0, 0.0], [1.5, 0.0]], np.zeros(2), 0.0), np.zeros(2), 0.0, 0.0)
    # Both move 0.4 m in +x: each detection must join its own track.
    trk.update(dets_from_world([[0.4, 0.0], [1.9, 0.0]], np.zeros(2), 0.0), np.zeros(2), 0.0, 0.1)
    vel = {t.track_id: t.velocity() for t in trk.tracks}
    np.testing.assert_allclose(vel[0], [4.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(vel[1], [4.0, 0.0], atol=1e-9)


def test_new_track_uses_the_decoded_speed_and_forecast_in_ego_frame():
    trk = Tracker()
    ego_xy, ego_yaw = np.array([3.0, 4.0]), np.pi / 2
    dets = dets_from_world([[3.0, 14.0]], ego_xy, ego_yaw, heading_world=np.pi / 2, speed=2.0)
    trk.update(dets, ego_xy, ego_yaw, 0.0)
    fc = trk.forecast((1.0,), ego_xy=ego_xy, ego_yaw=ego_yaw)
    np.testing.assert_allclose(fc.at(1.0)[0, :3], [12.0, 0.0, 0.0], atol=1e-9)  # 10 m ahead + 2 m/s x 1 s
    with pytest.raises(ValueError, match="horizon"):
        fc.at(0.5)


def test_time_going_backwards_is_an_error():
    trk = Tracker()
    trk.update(dets_from_world(np.zeros((0, 2)), np.zeros(2), 0.0), np.zeros(2), 0.0, 1.0)
    with pytest.raises(ValueError, match="reset"):
        trk.update(dets_from_world(np.zeros((0, 2)), np.zeros(2), 0.0), np.zeros(2), 0.0, 0.5)
