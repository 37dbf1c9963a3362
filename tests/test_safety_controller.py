"""The safety controller (safety_controller.py) driving the world's bicycle model (world/vehicle.py)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from interfuser_lite.driving.safety_controller import (
    FORCE_FORWARD_S,
    LIGHT_TIMEOUT_S,
    PID,
    STOP_HOLD_S,
    STUCK_AFTER_S,
    ControllerConfig,
    DeadlockTimeouts,
    SafetyController,
    TrafficRules,
    heading_error,
    route_speed,
)
from interfuser_lite.labels import density_map, waypoints_ego
from interfuser_lite.world.scene import ActorState
from interfuser_lite.world.vehicle import DT_S, BicycleState, Control, bicycle_step

LANE = np.stack([np.arange(-10.0, 400.0, 0.5), np.zeros(820)], axis=1)  # straight lane along +x at y = 0
NO_TRAFFIC = np.zeros(3)


def drive(ctl, state, steps, traffic=lambda k, s: NO_TRAFFIC, actors=(), t0=0.0):
    """Closed loop for `steps` world steps; perception every step. Returns the states."""
    out = []
    for k in range(steps):
        ego = ActorState(0, "car", state.x, state.y, state.yaw_rad, state.speed_mps, 4.5, 1.9, 1.5)
        dens = density_map(SimpleNamespace(ego=ego, actors=list(actors)))
        wp = waypoints_ego(LANE[LANE[:, 0] > state.x - 5.0], ego.xy, ego.yaw_rad)  # the route ahead
        c = ctl.step(dens, traffic(k, state), wp, ego.xy, ego.yaw_rad, state.speed_mps, t0 + k * DT_S, DT_S)
        state = bicycle_step(state, Control(c.steer, c.throttle, c.brake))
        out.append(state)
    return out


def test_pid_settles_on_the_lane_and_the_speed():
    ctl = SafetyController("none")
    states = drive(ctl, BicycleState(0.0, 1.0, 0.15, 0.0), steps=300)
    last = states[-40:]
    assert max(abs(s.y) for s in last) < 0.05
    assert max(abs(s.yaw_rad) for s in last) < 0.01
    assert max(abs(s.speed_mps - 6.5) for s in last) < 0.15
    assert max(abs(s.y) for s in states) < 1.3  # no big overshoot


def test_stop_on_red_go_on_green():
    ctl = SafetyController("lp")

    def red(k, s):
        return np.array([1.0, 0.0, 0.0]) if 100 <= k < 200 else NO_TRAFFIC

    states = drive(ctl, BicycleState(0.0, 0.0, 0.0, 6.0), steps=300, traffic=red)
    v = np.array([s.speed_mps for s in states])
    assert v[99] > 5.0
    assert v[140:200].max() == 0.0          # stopped well within 2 s and stays
    assert v[299] > 3.0                     # going again on green
    x_stop = states[199].x - states[99].x
    assert x_stop < 6.0 ** 2 / (2 * 8.0) + 1.0  # full brake (8 m/s^2) after the jerk limit


@pytest.mark.parametrize("x_start, v_start", [(0.0, 5.0), (29.0, 1.0)])  # at speed; creeping up
def test_stop_sign_stop_at_the_line_then_go_once(x_start, v_start):
    """The stop-sign output is on within 10 m (ego centre) before the line at x = 40 m,
    served or not (a model cannot tell a served sign): stop once in the zone, then go."""
    ctl = SafetyController("lp")

    def sign(k, s):
        return np.array([0.0, 1.0, 0.0]) if 30.0 <= s.x <= 40.0 else NO_TRAFFIC

    states = drive(ctl, BicycleState(x_start, 0.0, 0.0, v_start), steps=400, traffic=sign)
    v = np.array([s.speed_mps for s in states])
    stopped = np.flatnonzero(v < 0.1)
    assert stopped.size
    front = states[stopped[0]].x + 2.25
    assert 40.0 - 6.0 <= front <= 40.0  # world/infractions.py: a full stop with the front within 6 m
    # it stands still at least STOP_HOLD_S, then leaves and does not stop again
    run = np.split(stopped, np.flatnonzero(np.diff(stopped) > 1) + 1)
    assert len(run) == 1 and len(run[0]) * DT_S >= STOP_HOLD_S - DT_S
    assert v[-1] > 3.0


def test_stop_sign_emergency_mode_brakes_at_once():
    from dataclasses import replace

    from interfuser_lite.driving.safety_controller import ControllerConfig

    ctl = SafetyController("lp", config=replace(ControllerConfig(), stop_mode="emergency"))

    def sign(k, s):
        return np.array([0.0, 1.0, 0.0]) if 30.0 <= s.x <= 40.0 else NO_TRAFFIC

    states = drive(ctl, BicycleState(29.0, 0.0, 0.0, 1.0), steps=100, traffic=sign)
    first = next(s for s in states if s.speed_mps < 0.1)
    assert first.x + 2.25 < 40.0 - 6.0  # brakes where the sign was seen: too early to serve it



def test_traffic_rules_release_rearms_for_a_new_sign():
    rules = TrafficRules(stop_mode="emergency")
    assert rules.step(0.0, 1.0, 3.0, 0.05) == ("stop_sign", 0.0)
    for _ in range(int(STOP_HOLD_S / 0.05) + 1):
        rules.step(0.0, 1.0, 0.0, 0.05)
    assert rules.step(0.0, 1.0, 0.0, 0.05)[0] is None and rules.state == "released"
    for _ in range(40):  # the sign output goes off for 2 s: the sign is behind
        rules.step(0.0, 0.0, 3.0, 0.05)
    assert rules.state == "drive"
    assert rules.step(0.0, 1.0, 3.0, 0.05)[0] == "stop_sign"  # the next sign stops it again
    assert rules.step(1.0, 0.0, 3.0, 0.05) == ("light", 0.0)
    with pytest.raises(ValueError, match="stop_mode"):
        TrafficRules(stop_mode="rolling")


def test_line_mode_does_not_release_when_stopped_short_of_the_line():
    rules = TrafficRules(stop_mode="line")
    reason, cap = rules.step(0.0, 1.0, 5.0, 0.05)
    assert reason == "stop_sign" and 0.0 < cap < 6.0
    for _ in range(100):  # standing behind a queue, far from the line
        rules.step(0.0, 1.0, 0.0, 0.05)
    assert rules.state == "stopping"


@pytest.mark.parametrize("rule", ["lp", "reference"])
def test_halts_behind_a_stopped_car_and_none_hits_it(rule):
    parked = ActorState(7, "car", 45.0, 0.0, 0.0, 0.0, 4.5, 1.9, 1.5)
    states = drive(SafetyController(rule), BicycleState(0.0, 0.0, 0.0, 6.0), steps=400, actors=[parked])
    gap = parked.x - 2.25 - (states[-1].x + 2.25)
    assert states[-1].speed_mps < 0.05 and 0.0 < gap < 6.0
    states = drive(SafetyController("none"), BicycleState(0.0, 0.0, 0.0, 6.0), steps=400, actors=[parked])
    assert max(s.x for s in states) + 2.25 > parked.x - 2.25  # without the safety controller it drives into it


# ---- deadlock timeouts (the reference agent's escapes from a standstill)
def steps_for(seconds: float) -> int:
    return int(round(seconds / DT_S))


def test_a_car_stopped_for_a_minute_is_pushed_forward_once_then_stops_again():
    parked = ActorState(7, "car", 45.0, 0.0, 0.0, 0.0, 4.5, 1.9, 1.5)   # a phantom would look the same
    n = steps_for(STUCK_AFTER_S + 20.0)
    on = drive(SafetyController("lp"), BicycleState(0.0, 0.0, 0.0, 6.0), steps=n, actors=[parked])
    off = drive(SafetyController("lp", config=ControllerConfig(deadlock_timeouts=False)),
                BicycleState(0.0, 0.0, 0.0, 6.0), steps=n, actors=[parked])
    x_on, x_off = np.array([s.x for s in on]), np.array([s.x for s in off])
    stopped_at = int(np.argmax(x_off > x_off[-1] - 1e-6))
    assert x_off[-1] == x_off[stopped_at] and off[-1].speed_mps < 0.05      # off: stopped for good
    before = stopped_at + steps_for(STUCK_AFTER_S) - 20
    assert np.allclose(x_on[:before], x_off[:before])                     # the same until the minute is up
    push = x_on[-1] - x_off[-1]
    assert 0.2 < push < 3.0                 # 0.6 s of throttle: a nudge, not a drive through
    assert on[-1].speed_mps < 0.05          # and the controller holds it again


def test_a_light_output_stuck_on_red_is_ignored_after_longer_than_any_red_phase():
    def red_from(k0):
        return lambda k, s: np.array([1.0, 0.0, 0.0]) if k >= k0 else NO_TRAFFIC

    def speeds(config, seconds):
        states = drive(SafetyController("lp", config=config), BicycleState(0.0, 0.0, 0.0, 0.0),
                       steps=steps_for(seconds), traffic=red_from(0))
        return np.array([s.speed_mps for s in states])

    v = speeds(ControllerConfig(), LIGHT_TIMEOUT_S + 3.0)
    assert v[:steps_for(LIGHT_TIMEOUT_S) - 1].max() == 0.0    # a red of 34 s (the longest phase) is obeyed
    assert v[-1] > 0.5                                          # a "red" of 50 s is a misreading: go
    assert speeds(ControllerConfig(deadlock_timeouts=False), LIGHT_TIMEOUT_S + 3.0).max() == 0.0


def test_the_force_forward_lasts_its_time_and_driving_winds_the_count_back():
    t = DeadlockTimeouts()
    assert not any(t.force_forward(0.0, DT_S) for _ in range(steps_for(STUCK_AFTER_S)))
    assert sum(t.force_forward(0.0, DT_S) for _ in range(steps_for(5.0))) == steps_for(FORCE_FORWARD_S)
    t.reset()
    for _ in range(steps_for(STUCK_AFTER_S - 1.0)):
        t.force_forward(0.0, DT_S)
    for _ in range(steps_for(1.0)):         # one second of driving takes ten off the count
        t.force_forward(3.0, DT_S)
    assert t.stopped_s == pytest.approx(STUCK_AFTER_S - 11.0, abs=1e-6)


def test_one_speed_limit_and_the_margin_from_the_config():
    """v_route on a free straight road is the LP's v_max (one speed limit, 6.5 / f with a safety factor),
    and the margin s = max(s' - s_bar, 0) is the config's s_bar_m."""
    from interfuser_lite.driving.safety_lp import LPParams

    parked = ActorState(7, "car", 20.0, 0.0, 0.0, 0.0, 4.5, 1.9, 1.5)
    ego = ActorState(0, "car", 0.0, 0.0, 0.0, 6.0, 4.5, 1.9, 1.5)
    wp = waypoints_ego(LANE[LANE[:, 0] > -5.0], ego.xy, ego.yaw_rad)
    free = density_map(SimpleNamespace(ego=ego, actors=[]))
    blocked = density_map(SimpleNamespace(ego=ego, actors=[parked]))
    for v_max in (6.5, 13.0):
        rec = SafetyController("none", LPParams(v_max=v_max)).plan_speed(free, wp, ego.xy, 0.0, 6.0, 0.0)
        assert rec.v_route == v_max and rec.v_plan == v_max
    for s_bar in (2.0, 5.0):
        rec = SafetyController("lp", config=ControllerConfig(s_bar_m=s_bar)).plan_speed(blocked, wp, ego.xy, 0.0,
                                                                                       6.0, 0.0)
        assert np.isfinite(rec.s_prime).all()
        assert rec.s == pytest.approx(tuple(max(s - s_bar, 0.0) for s in rec.s_prime))


def test_helpers():
    assert heading_error(np.array([[2.0, 2.0], [4.0, 4.0]])) == pytest.approx(np.pi / 4)
    assert route_speed(np.stack([np.arange(2.0, 21, 2), np.zeros(10)], 1), 6.5, lat_acc=2.0) == 6.5
    theta = np.linspace(0.2, 2.0, 10)
    arc = np.stack([8 * np.sin(theta), 8 * (1 - np.cos(theta))], 1)  # radius 8 m
    assert route_speed(arc, 6.5, lat_acc=2.0) == pytest.approx(4.0, rel=0.1)
    pid = PID(1.0, 1.0, 0.0, i_limit=0.5)
    for _ in range(100):
        pid.step(1.0, 0.1)
    assert pid.integral == 0.5  # anti-windup
    with pytest.raises(ValueError, match="speed_rule"):
        SafetyController("fast")
