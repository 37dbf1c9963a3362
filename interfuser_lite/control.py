"""The safety controller: perception outputs -> desired speed -> PID -> Control.

Paper section 3.4 and appendix; SPEC.md section 6. One `SafetyController.step` runs

    density map --decode--> objects --track--> forecasts at 0.5 / 1 / 2 s
      --sweep along the waypoints--> s1', s2' --margin--> s1, s2 --LP--> v_d
    waypoints --heading PID--> steer;   v_d --speed PID--> throttle / brake
    traffic probabilities --rules--> emergency stop (light not green; stop sign: stop, then go)

Speed rules (`speed_rule`):
- "lp": the paper's linear programme (`safety_lp.desired_speed`); infeasible -> brake.
- "reference": after the public reference implementation, which has no LP: the speed
  follows the waypoints and is capped by a hand-tuned function of the free distance to
  the nearest object on the path (objects now and forecast at 1 s), here
  v_d = min(v_route, max(d - s_bar, 0) / REF_HEADWAY_S) with REF_HEADWAY_S = 1.5 s and
  v_d = 0 below REF_STOP_M = 1 m of free distance beyond s_bar. This is our simple
  version of its behaviour as the paper describes it, not its code.
- "none": no safety controller (the paper's "No safety contrl" row): the speed comes
  from the waypoints alone (v_route below), objects are ignored; traffic rules still apply.

v_route ("the speed from the waypoints"): our waypoints are spaced by arc length (2 m),
not by time, so their spacing carries no speed; v_route is v_max. Optionally
(`ControllerConfig.curve_lat_acc_mps2`) it is lowered on curves so that the lateral
acceleration stays below that bound; off by default, since the heading PID tracks
minitown's tightest turns (radius ~6 m) at 6.5 m/s within 0.4 m. The LP uses v_max
directly (the paper's LP knows no curvature) unless `curve_limit_lp=True`.

Frames: ego frame (x forward, y left [m]); steer > 0 turns left (world/agent_api.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from interfuser_lite.decode import Detections, decode_density
from interfuser_lite.safety import EGO_LENGTH_M, EGO_WIDTH_M, apply_margin, free_distance, safe_distances
from interfuser_lite.safety_lp import LPParams, LPResult, desired_speed
from interfuser_lite.tracker import Forecast, Tracker

SpeedRule = Literal["lp", "reference", "none"]
SPEED_RULES = ("lp", "reference", "none")

# Traffic rules.
TRAFFIC_PROB = 0.5           # a traffic output above this is believed
STOP_SPEED_MPS = 0.1         # [m/s] "stopped" at a stop sign
STOP_HOLD_S = 1.0            # [s] stand still this long at a stop sign before going
STOP_RELEASE_M = 15.0        # [m] after going, ignore the stop-sign output this far ...
STOP_CLEAR_S = 1.0           # [s] ... or until it has been off this long (the sign is behind)

# Speed rules.
REF_HEADWAY_S = 1.5          # [s] "reference" rule: free distance / headway
REF_STOP_M = 1.0             # [m] "reference" rule: stop below this free distance (after s_bar)
HOLD_BRAKE = 1.0             # brake held when stopped with v_d = 0


class PID:
    """A discrete PID with a clamped integral (anti-windup) and a derivative on the error."""

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, i_limit: float = 1.0):
        self.kp, self.ki, self.kd, self.i_limit = kp, ki, kd, i_limit
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.prev_error: float | None = None

    def step(self, error: float, dt_s: float) -> float:
        self.integral = float(np.clip(self.integral + error * dt_s, -self.i_limit, self.i_limit))
        deriv = 0.0 if self.prev_error is None or dt_s <= 0 else (error - self.prev_error) / dt_s
        self.prev_error = error
        return self.kp * error + self.ki * self.integral + self.kd * deriv


@dataclass
class ControlOut:
    """What the controller commands (the world's `Control` is built from it by the agent)."""

    steer: float     # [-1, 1], > 0 turns left
    throttle: float  # [0, 1]
    brake: float     # [0, 1]


@dataclass
class ControllerConfig:
    """Gains and limits of the low-level controller and the speed rules."""

    steer_kp: float = 1.6          # steer per rad of heading error: tuned on world/vehicle.py,
    steer_ki: float = 0.0          # town05 routes at 6.5 m/s: max cross-track error ~0.35 m
    steer_kd: float = 0.0          # a derivative term only amplified waypoint noise
    speed_kp: float = 0.6          # throttle per m/s of speed error
    speed_ki: float = 0.2
    speed_kd: float = 0.0
    brake_gain: float = 0.5        # brake per m/s of overspeed
    throttle_max: float = 0.8
    stop_speed_mps: float = 0.3    # v_d below this and speed below 0.5 m/s: hold the brake
    v_max_route: float = 6.5       # [m/s] v_route on a straight road
    curve_lat_acc_mps2: float | None = None  # [m/s^2] optional curve limit of v_route
    curve_limit_lp: bool = False   # also cap the LP's v_d by the curve speed
    lp_form: str = "paper"         # "paper" | "consistent" (safety_lp)
    lp_solver: str = "closed"      # "closed" | "cvxpy"
    decode_threshold1: float = 0.9
    decode_threshold2: float = 0.5
    decode_merge_m: float | None = 1.0  # drop duplicate detections of one object (decode.py)


def heading_error(waypoints_ego: np.ndarray) -> float:
    """Angle [rad] to the mean of the first two waypoints (paper: the desired heading)."""
    aim = np.asarray(waypoints_ego, dtype=np.float64)[:2].mean(axis=0)
    if np.hypot(*aim) < 1e-3:
        return 0.0
    return float(np.arctan2(aim[1], aim[0]))


def route_speed(waypoints_ego: np.ndarray, v_max: float, lat_acc: float | None = None) -> float:
    """v_route [m/s]: v_max, lowered on curves (lateral acceleration <= lat_acc) if lat_acc is given.

    Curvature: the largest heading change per metre over the first five waypoints.
    """
    if lat_acc is None:
        return v_max
    wp = np.concatenate([np.zeros((1, 2)), np.asarray(waypoints_ego, dtype=np.float64)[:5]])
    seg = np.diff(wp, axis=0)
    length = np.linalg.norm(seg, axis=1)
    ok = length > 1e-3
    if ok.sum() < 2:
        return v_max
    yaw = np.unwrap(np.arctan2(seg[ok, 1], seg[ok, 0]))
    kappa = np.max(np.abs(np.diff(yaw)) / (0.5 * (length[ok][1:] + length[ok][:-1])))
    if kappa < 1e-6:
        return v_max
    return float(min(v_max, np.sqrt(lat_acc / kappa)))


class TrafficRules:
    """Emergency stops from the traffic outputs: a light not green; a stop sign (stop, then go).

    Stop-sign states: "drive" -> (sign seen) "stopping" -> (stood STOP_HOLD_S below
    STOP_SPEED_MPS) "released": the sign output is ignored until it has been off for
    STOP_CLEAR_S or the car has gone STOP_RELEASE_M, so the same sign stops it once.
    """

    def __init__(self, prob: float = TRAFFIC_PROB):
        self.prob = prob
        self.reset()

    def reset(self) -> None:
        self.state = "drive"
        self.stopped_s = 0.0
        self.released_m = 0.0
        self.clear_s = 0.0

    def step(self, light_prob: float, stop_prob: float, speed_mps: float, dt_s: float) -> str | None:
        """Returns the reason to stop now ("light", "stop_sign") or None."""
        sign = stop_prob > self.prob
        if self.state == "drive" and sign:
            self.state, self.stopped_s = "stopping", 0.0
        elif self.state == "stopping":
            self.stopped_s = self.stopped_s + dt_s if abs(speed_mps) < STOP_SPEED_MPS else 0.0
            if self.stopped_s >= STOP_HOLD_S:
                self.state, self.released_m, self.clear_s = "released", 0.0, 0.0
        elif self.state == "released":
            self.released_m += abs(speed_mps) * dt_s
            self.clear_s = 0.0 if sign else self.clear_s + dt_s
            if self.clear_s >= STOP_CLEAR_S or self.released_m >= STOP_RELEASE_M:
                self.state = "drive"
                if sign:  # a new sign right away
                    self.state, self.stopped_s = "stopping", 0.0
        if light_prob > self.prob:
            return "light"
        if self.state == "stopping":
            return "stop_sign"
        return None


@dataclass
class StepRecord:
    """Everything one controller step saw and decided (for the mind map and debugging)."""

    t_s: float
    detections: Detections
    forecast: Forecast | None          # ego frame
    waypoints: np.ndarray              # (L, 2) ego frame
    s_prime: tuple[float, float]       # (s1', s2') [m]
    s: tuple[float, float]             # (s1, s2) [m] after the margin
    lp: LPResult | None
    v_route: float                     # [m/s]
    v_plan: float                      # [m/s] from the speed rule (before traffic rules)
    plan_reason: str | None            # "lp_infeasible" or None
    speed_mps: float
    v_desired: float = 0.0             # [m/s] after the traffic rules (set by `act`)
    stop_reason: str | None = None     # "light" | "stop_sign" | "lp_infeasible" | None
    control: ControlOut = field(default_factory=lambda: ControlOut(0.0, 0.0, 0.0))


class SafetyController:
    """decode -> track -> safe distances -> speed rule -> PID, one call per control step."""

    def __init__(
        self,
        speed_rule: SpeedRule = "lp",
        params: LPParams = LPParams(),
        config: ControllerConfig = ControllerConfig(),
        ego_length: float = EGO_LENGTH_M,
        ego_width: float = EGO_WIDTH_M,
    ):
        if speed_rule not in SPEED_RULES:
            raise ValueError(f"speed_rule must be one of {SPEED_RULES}, got {speed_rule!r}")
        self.speed_rule, self.params, self.cfg = speed_rule, params, config
        self.ego_length, self.ego_width = ego_length, ego_width
        self.tracker = Tracker()
        self.rules = TrafficRules()
        self.steer_pid = PID(config.steer_kp, config.steer_ki, config.steer_kd)
        self.speed_pid = PID(config.speed_kp, config.speed_ki, config.speed_kd)
        self.last_perception_t: float | None = None
        self.last_record: StepRecord | None = None

    def reset(self) -> None:
        self.tracker.reset()
        self.rules.reset()
        self.steer_pid.reset()
        self.speed_pid.reset()
        self.last_perception_t = None
        self.last_record = None

    # ------------------------------------------------------------------ desired speed
    def plan_speed(
        self,
        density_si: np.ndarray,
        waypoints_ego: np.ndarray,
        ego_xy: np.ndarray,
        ego_yaw: float,
        speed_mps: float,
        t_s: float,
    ) -> StepRecord:
        """Perception step: decode, track, safe distances and the speed rule (no traffic rules)."""
        cfg = self.cfg
        det = decode_density(density_si, cfg.decode_threshold1, cfg.decode_threshold2, merge_m=cfg.decode_merge_m)
        self.tracker.update(det, ego_xy, ego_yaw, t_s)
        self.last_perception_t = t_s
        fc = self.tracker.forecast(ego_xy=ego_xy, ego_yaw=ego_yaw)
        v_max_route = min(cfg.v_max_route, self.params.v_max)
        v_route = route_speed(waypoints_ego, v_max_route, cfg.curve_lat_acc_mps2)
        v0 = max(float(speed_mps), 0.0)
        lp = None
        reason = None
        if self.speed_rule == "none":
            s_p, s = (np.inf, np.inf), (np.inf, np.inf)
            v_d = v_route
        else:
            s1p, s2p = safe_distances(waypoints_ego, fc, self.ego_length, self.ego_width)
            s_p = (s1p, s2p)
            s = (float(apply_margin(s1p, self.params.s_bar)), float(apply_margin(s2p, self.params.s_bar)))
            if self.speed_rule == "lp":
                lp = desired_speed(v0, s[0], s[1], self.params, solver=cfg.lp_solver, form=cfg.lp_form)
                v_d = lp.v1 if lp.feasible else 0.0
                if cfg.curve_limit_lp:
                    v_d = min(v_d, v_route)
                if not lp.feasible:
                    reason = "lp_infeasible"
            else:  # "reference"
                d_now = free_distance(waypoints_ego, fc.now, self.ego_length, self.ego_width)
                d = min(d_now, s2p)
                free = max(d - self.params.s_bar, 0.0)
                v_d = 0.0 if free < REF_STOP_M else min(v_route, free / REF_HEADWAY_S)
        return StepRecord(t_s, det, fc, np.asarray(waypoints_ego, dtype=np.float64), s_p, s, lp,
                          v_route, float(v_d), reason, float(speed_mps))

    # ------------------------------------------------------------------ low level
    def act(self, record: StepRecord, traffic_probs: np.ndarray, speed_mps: float, dt_s: float) -> ControlOut:
        """Control step (20 Hz): traffic rules, then PID on heading and on speed."""
        cfg = self.cfg
        light, stop = float(traffic_probs[0]), float(traffic_probs[1])
        reason = self.rules.step(light, stop, speed_mps, dt_s) or record.plan_reason
        v_d = 0.0 if reason is not None else record.v_plan
        steer = float(np.clip(self.steer_pid.step(heading_error(record.waypoints), dt_s), -1.0, 1.0))
        if reason is not None and reason != "lp_infeasible":
            throttle, brake = 0.0, 1.0       # emergency stop (paper section 3.4)
            self.speed_pid.reset()
        elif reason == "lp_infeasible":
            throttle, brake = 0.0, 1.0       # no safe speed profile exists: brake
            self.speed_pid.reset()
        elif v_d < cfg.stop_speed_mps and speed_mps < 0.5:
            throttle, brake = 0.0, HOLD_BRAKE
            self.speed_pid.reset()
        else:
            u = self.speed_pid.step(v_d - speed_mps, dt_s)
            if speed_mps > v_d + 0.2 and u < 0:
                throttle, brake = 0.0, float(np.clip(cfg.brake_gain * (speed_mps - v_d), 0.0, 1.0))
            else:
                throttle, brake = float(np.clip(u, 0.0, cfg.throttle_max)), 0.0
        record.v_desired = v_d
        record.stop_reason = reason
        record.control = ControlOut(steer, throttle, brake)
        self.last_record = record
        return record.control

    def step(
        self,
        density_si: np.ndarray,
        traffic_probs: np.ndarray,
        waypoints_ego: np.ndarray,
        ego_xy: np.ndarray,
        ego_yaw: float,
        speed_mps: float,
        t_s: float,
        dt_s: float,
    ) -> ControlOut:
        """plan_speed + act in one call (perception and control at the same rate)."""
        return self.act(self.plan_speed(density_si, waypoints_ego, ego_xy, ego_yaw, speed_mps, t_s),
                        traffic_probs, speed_mps, dt_s)
