"""Safe distances along the predicted path (safe_distance.py) on crafted scenes."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.driving.decode import KIND_PEDESTRIAN, Detections
from interfuser_lite.driving.safe_distance import (
    apply_margin,
    boxes_overlap,
    free_distance,
    safe_distances,
    sample_path,
)
from interfuser_lite.driving.tracker import Tracker
from interfuser_lite.world.geometry import box_corners, convex_overlap

STRAIGHT = np.stack([np.arange(2.0, 21.0, 2.0), np.zeros(10)], axis=1)  # (10, 2) ego frame
EGO_L, EGO_W = 4.5, 1.9


def test_car_stopped_10m_ahead_in_the_lane():
    car = np.array([[10.0, 0.0, 0.0, 4.5, 1.9]])  # centre 10 m ahead: its rear at 7.75 m
    s1p, s2p = safe_distances(STRAIGHT, (car, car), EGO_L, EGO_W)
    # The ego front (at s + 2.25) reaches the car's rear (7.75) at s = 5.5 m; last free sample 5.25 m.
    assert s1p == pytest.approx(5.25) and s2p == pytest.approx(5.25)
    assert apply_margin(s1p) == pytest.approx(3.25)


def test_object_beside_the_path_does_not_block_it():
    parked = np.array([[8.0, 3.5, 0.0, 4.5, 1.9]])  # the next lane, 3.5 m to the left
    assert free_distance(STRAIGHT, parked, EGO_L, EGO_W) == pytest.approx(20.0)


def test_curved_path_is_blocked_by_an_object_on_the_curve_only():
    theta = np.linspace(0.2, np.pi / 2, 10)  # a left turn of radius 12 m
    path = np.stack([12 * np.sin(theta), 12 * (1 - np.cos(theta))], axis=1)
    on_curve = np.array([[12 * np.sin(1.0), 12 * (1 - np.cos(1.0)), 1.0, 4.5, 1.9]])
    straight_ahead = np.array([[14.0, 0.0, 0.0, 4.5, 1.9]])  # where a straight path would go
    assert free_distance(path, on_curve, EGO_L, EGO_W) < 12.0 * 1.0 - 2.0
    assert free_distance(path, straight_ahead, EGO_L, EGO_W) > 14.0


def test_crossing_pedestrian_blocks_s2_but_not_s1():
    """A pedestrian 4 m to the left of the lane at 10 m, walking right at 3 m/s: in the path at 1 s only."""
    trk = Tracker()
    for k in range(5):
        t = 0.1 * k
        y = 4.0 + 3.0 * 0.4 - 3.0 * t  # reaches y = 4.0 at t = 0.4 (the last frame)
        det = Detections(
            x=np.array([10.0]), y=np.array([y]), heading=np.array([-np.pi / 2]), half_length=np.array([0.5]),
            half_width=np.array([0.5]), speed=np.array([3.0]), prob=np.ones(1),
            kind=np.array([KIND_PEDESTRIAN]), row=np.zeros(1, int), col=np.zeros(1, int),
        )
        trk.update(det, np.zeros(2), 0.0, t)
    fc = trk.forecast(ego_xy=np.zeros(2), ego_yaw=0.0)
    np.testing.assert_allclose(fc.at(0.5)[0, 1], 2.5, atol=1e-9)  # y at 0.5 s: beside the ego's 0.95 m half width
    np.testing.assert_allclose(fc.at(1.0)[0, 1], 1.0, atol=1e-9)  # y at 1 s: inside
    s1p, s2p = safe_distances(STRAIGHT, fc, EGO_L, EGO_W)
    assert s1p == pytest.approx(20.0)
    # the pedestrian box (1 m) spans x 9.5..10.5; the ego front reaches 9.5 at s = 7.25 -> 7.0 free
    assert s2p == pytest.approx(7.0)


def test_already_overlapping_gives_zero():
    assert free_distance(STRAIGHT, np.array([[0.0, 0.5, 0.3, 4.5, 1.9]]), EGO_L, EGO_W) == 0.0


def test_vectorised_sat_agrees_with_geometry_convex_overlap():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(-5, 5, (60, 2)), rng.uniform(-np.pi, np.pi, 60), rng.uniform(0.3, 5, (60, 2))])
    b = np.column_stack([rng.uniform(-5, 5, (40, 2)), rng.uniform(-np.pi, np.pi, 40), rng.uniform(0.3, 5, (40, 2))])
    got = boxes_overlap(a, b)
    want = np.array([[convex_overlap(box_corners(*p), box_corners(*q)) for q in b] for p in a])
    assert got.any() and not got.all()
    np.testing.assert_array_equal(got, want)


def test_sample_path_spacing_and_bad_input():
    arc, xy, yaw = sample_path(STRAIGHT)
    assert arc[1] - arc[0] == pytest.approx(0.25) and arc[-1] == pytest.approx(20.0)
    np.testing.assert_allclose(xy[:, 0], arc)
    with pytest.raises(ValueError, match="waypoints"):
        sample_path(np.zeros((10, 3)))
