"""Bicycle-model kinematics and actuator limits (world/vehicle.py)."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite.world.vehicle import (
    ACCEL_MAX_MPS2,
    BRAKE_MAX_MPS2,
    DT_S,
    STEER_MAX_RAD,
    STEER_RATE_RADPS,
    WHEELBASE_M,
    BicycleState,
    Control,
    bicycle_step,
)


def drive(state, control, seconds):
    for _ in range(int(round(seconds / DT_S))):
        state = bicycle_step(state, control)
    return state


def test_straight_acceleration_is_bounded_and_along_heading():
    s = drive(BicycleState(0.0, 0.0, np.pi / 2), Control(0.0, 1.0, 0.0), 2.0)
    assert abs(s.x) < 1e-9 and s.y > 0                       # moved north, along its heading
    assert 0.8 * ACCEL_MAX_MPS2 * 2.0 < s.speed_mps <= ACCEL_MAX_MPS2 * 2.0
    assert s.y <= 0.5 * ACCEL_MAX_MPS2 * 2.0**2 + 1e-9        # never more than the accel limit allows


def test_brake_stops_and_never_reverses():
    s = BicycleState(0.0, 0.0, 0.0, speed_mps=8.0)
    s = drive(s, Control(0.0, 0.0, 1.0), 3.0)
    assert s.speed_mps == 0.0
    # the stopping distance is at least that of the braking limit
    s2 = BicycleState(0.0, 0.0, 0.0, speed_mps=8.0)
    s2 = drive(s2, Control(0.0, 0.0, 1.0), 3.0)
    assert s2.x >= 8.0**2 / (2 * BRAKE_MAX_MPS2) - 1e-6


def test_steering_rate_limit():
    s = bicycle_step(BicycleState(0.0, 0.0, 0.0, 5.0), Control(1.0, 0.0, 0.0))
    assert np.isclose(s.steer_rad, STEER_RATE_RADPS * DT_S)
    s = drive(s, Control(1.0, 0.0, 0.0), 2.0)
    assert np.isclose(s.steer_rad, STEER_MAX_RAD)


def test_steady_turn_radius_matches_bicycle_model():
    """At constant speed and wheel angle the car drives a circle of radius L / (cos(beta) tan(delta))."""
    v, steer = 4.0, 0.3
    s = drive(BicycleState(0.0, 0.0, 0.0, v), Control(steer, 0.0, 0.0), 1.0)   # wheel reaches its angle
    s = BicycleState(s.x, s.y, s.yaw_rad, v, s.steer_rad, 0.0)
    pts = []
    for _ in range(400):
        s = bicycle_step(s, Control(steer, 0.03 * v / ACCEL_MAX_MPS2, 0.0))   # throttle balances drag
        pts.append((s.x, s.y))
    pts = np.array(pts)
    delta = steer * STEER_MAX_RAD
    beta = np.arctan(0.5 * np.tan(delta))
    radius = WHEELBASE_M / (np.cos(beta) * np.tan(delta))
    # least-squares circle (Kasa): x^2 + y^2 = 2 a x + 2 b y + c
    A = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    a, b, _c = np.linalg.lstsq(A, (pts**2).sum(1), rcond=None)[0]
    r = np.linalg.norm(pts - [a, b], axis=1)
    assert abs(r.mean() - radius) / radius < 0.05
    assert r.std() < 0.05 * radius


def test_left_steer_turns_left():
    s = drive(BicycleState(0.0, 0.0, 0.0, 5.0), Control(0.5, 0.2, 0.0), 1.0)
    assert s.yaw_rad > 0 and s.y > 0


@settings(max_examples=40, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=False) | st.floats(-5, 5),
       st.floats(allow_nan=True, allow_infinity=False) | st.floats(-5, 5), st.floats(-5, 5))
def test_control_clipped_to_ranges(steer, throttle, brake):
    c = Control(steer, throttle, brake).clipped()
    assert -1.0 <= c.steer <= 1.0 and 0.0 <= c.throttle <= 1.0 and 0.0 <= c.brake <= 1.0
