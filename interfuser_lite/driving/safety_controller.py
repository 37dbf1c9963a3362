"""The safety controller: perception outputs -> desired speed -> PID -> Control.

Paper Section 3.3 and Appendix B; docs/DESIGN.md section 6. One `SafetyController.step` runs

    density map --decode--> objects --track--> forecasts at 0.5 / 1 / 2 s
      --sweep along the waypoints--> s1', s2' --margin--> s1, s2 --LP--> v_d
    waypoints --heading PID--> steer;   v_d --speed PID--> throttle / brake
    traffic probabilities --rules--> emergency stop (light not green; stop sign: stop, then go)

Speed rules (`speed_rule`):
- "lp": the paper's linear programme (`safety_lp.desired_speed`); infeasible -> brake (our
  rule: Appendix B does not say; docs/DESIGN.md section 9).
- "reference": after the public reference implementation, which has no LP: the speed
  follows the waypoints and is capped by a hand-tuned function of the free distance to
  the nearest object on the path (objects now and forecast at 1 s), here
  v_d = min(v_route, max(d - s_bar, 0) / REF_HEADWAY_S) with REF_HEADWAY_S = 1.5 s and
  v_d = 0 below REF_STOP_M = 1 m of free distance beyond s_bar. This is our simple
  version of its behaviour as the paper describes it, not its code.
- "none": no safety controller, our version of the paper's "No safety contrl" row (Table 3;
  the paper says only that the model then outputs waypoints directly, not where the speed
  comes from): the speed is v_route (below), objects are ignored; traffic rules still apply.

Deadlock timeouts (`DeadlockTimeouts`; not in the paper, in its public reference agent, which
the leaderboard entry drove with): a car stopped for STUCK_AFTER_S is pushed forward for
FORCE_FORWARD_S whatever the objects say, and a light output that says "not green" for
LIGHT_TIMEOUT_S - longer than any red phase - is ignored for LIGHT_IGNORE_S. A phantom
object or a light misread then costs a minute, not the route. On by default; off with
`ControllerConfig(deadlock_timeouts=False)` (`evaluate --no-deadlock-timeouts`).
The agents build their `ControllerConfig` and `LPParams` from a `driving.config.DrivingConfig`
(the safety factor's margin s_bar = 2 f and speed limit v_max = 6.5 / f among them).

v_route ("the speed from the waypoints"): our waypoints are spaced by arc length (2 m),
not by time, so their spacing carries no speed; v_route is the LP's v_max (`LPParams.v_max`:
one speed limit for the LP and the waypoints). Optionally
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

from interfuser_lite.driving.decode import MERGE_RADIUS_M, THRESHOLD1, THRESHOLD2, Detections, decode_density
from interfuser_lite.driving.safe_distance import S_BAR_M, apply_margin, free_distance, safe_distances
from interfuser_lite.driving.safety_lp import LPParams, LPResult, desired_speed
from interfuser_lite.driving.tracker import Forecast, Tracker
from interfuser_lite.labels import STOP_SIGN_LABEL_RANGE_M
from interfuser_lite.world.vehicle import EGO_LENGTH_M, EGO_WIDTH_M, Control

SpeedRule = Literal["lp", "reference", "none"]
SPEED_RULES = ("lp", "reference", "none")

# Traffic rules.
TRAFFIC_PROB = 0.5           # a traffic output above this is believed
STOP_SPEED_MPS = 0.1         # [m/s] "stopped" at a stop sign
STOP_HOLD_S = 1.0            # [s] stand still this long at a stop sign before going
STOP_RELEASE_M = 15.0        # [m] after going, ignore the stop-sign output this far ...
STOP_CLEAR_S = 1.0           # [s] ... or until it has been off this long (the sign is behind)
STOP_SIGN_RANGE_M = STOP_SIGN_LABEL_RANGE_M  # [m] the stop-sign output rises with the line this far ahead
STOP_FRONT_GAP_M = 4.0       # [m] stand with the front this far before the line (served within 6 m)
STOP_DECEL_MPS2 = 3.0        # [m/s^2] braking to the line
STOP_CAP_MARGIN_M = 0.5      # [m] the speed cap reaches 0 this much before the planned point
STOP_REACHED_M = 1.5         # [m] standing within this of the planned point counts as at the line

# Speed rules.
REF_HEADWAY_S = 1.5          # [s] "reference" rule: free distance / headway
REF_STOP_M = 1.0             # [m] "reference" rule: stop below this free distance (after s_bar)
HOLD_BRAKE = 1.0             # brake held when stopped with v_d = 0

# Deadlock timeouts (the reference agent's counts of 20 Hz steps, in seconds).
STUCK_SPEED_MPS = 0.2        # [m/s] slower than this counts as stopped
STUCK_AFTER_S = 60.0         # [s] stopped this long (moving winds the count back 10x as fast) ...
FORCE_FORWARD_S = 0.6        # [s] ... drive forward this long, objects, LP and rules ignored
FORCE_THROTTLE = 0.8
LIGHT_TIMEOUT_PROB = 0.7     # a light output above this ...
LIGHT_TIMEOUT_S = 50.0       # [s] ... this long (the longest red phase here is 34 s) ...
LIGHT_IGNORE_S = 4.0         # [s] ... is ignored this long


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
    s_bar_m: float = S_BAR_M       # [m] s = max(s' - s_bar, 0) (safe_distance.apply_margin); 2 f with factor f
    curve_lat_acc_mps2: float | None = None  # [m/s^2] optional curve limit of v_route
    curve_limit_lp: bool = False   # also cap the LP's v_d by the curve speed
    stop_mode: str = "line"        # stop signs: "line" (brake to the expected line) | "emergency"
    lp_form: str = "paper"         # "paper" | "consistent" (safety_lp)
    lp_solver: str = "closed"      # "closed" | "cvxpy"
    decode_threshold1: float = THRESHOLD1
    decode_threshold2: float = THRESHOLD2
    decode_merge_m: float | None = MERGE_RADIUS_M  # [m] drop duplicate detections of one object (decode.py)
    deadlock_timeouts: bool = True      # the reference agent's escapes (DeadlockTimeouts)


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
    """Stops from the traffic outputs: a light not green; a stop sign (stop, then go).

    Light: an emergency stop while the light output is above `prob` (paper Section 3.3).

    Stop sign, states "drive" -> (sign seen) "stopping" -> (stood STOP_HOLD_S below
    STOP_SPEED_MPS at the line) "released": the sign output is then ignored until it has
    been off for STOP_CLEAR_S or the car has gone STOP_RELEASE_M, so one sign stops it once.
    stop_mode="emergency" (the paper's words) brakes at once when the sign is seen.
    stop_mode="line" (default) uses what the output means: it rises when the stop line is
    STOP_SIGN_RANGE_M ahead of the ego centre (labels.STOP_SIGN_LABEL_RANGE_M), so the car
    brakes to stand with its front STOP_FRONT_GAP_M before the line (speed cap
    sqrt(2 a d) over the distance d left, a = STOP_DECEL_MPS2): a stop only counts near the
    line (world/infractions.py: within 6 m), and an emergency stop from a crawl would come
    too early. Standing still farther back (behind a queue) does not serve the sign.
    """

    def __init__(self, prob: float = TRAFFIC_PROB, stop_mode: str = "line", ego_length: float = EGO_LENGTH_M):
        if stop_mode not in ("line", "emergency"):
            raise ValueError(f"stop_mode must be 'line' or 'emergency', got {stop_mode!r}")
        self.prob, self.stop_mode = prob, stop_mode
        self.stop_at_m = max(STOP_SIGN_RANGE_M - 0.5 * ego_length - STOP_FRONT_GAP_M, 0.0)
        self.reset()

    def reset(self) -> None:
        self.state = "drive"
        self.stopped_s = 0.0
        self.travelled_m = 0.0  # since the sign was seen ("stopping") or since leaving ("released")
        self.clear_s = 0.0

    def _start_stopping(self) -> None:
        self.state, self.stopped_s, self.travelled_m = "stopping", 0.0, 0.0

    def step(self, light_prob: float, stop_prob: float, speed_mps: float, dt_s: float) -> tuple[str | None, float]:
        """One control step. Returns (reason, v_cap): reason "light" / "stop_sign" / None,
        v_cap [m/s] the highest speed allowed now (0: brake; inf: no limit)."""
        sign = stop_prob > self.prob
        v = abs(speed_mps)
        if self.state == "drive" and sign:
            self._start_stopping()
        elif self.state == "stopping":
            self.travelled_m += v * dt_s
            at_line = self.stop_mode == "emergency" or self.travelled_m >= self.stop_at_m - STOP_REACHED_M
            self.stopped_s = self.stopped_s + dt_s if (v < STOP_SPEED_MPS and at_line) else 0.0
            if self.stopped_s >= STOP_HOLD_S:
                self.state, self.travelled_m, self.clear_s = "released", 0.0, 0.0
        elif self.state == "released":
            self.travelled_m += v * dt_s
            self.clear_s = 0.0 if sign else self.clear_s + dt_s
            if self.clear_s >= STOP_CLEAR_S or self.travelled_m >= STOP_RELEASE_M:
                self.state = "drive"
                if sign:  # a new sign right away
                    self._start_stopping()
        if light_prob > self.prob:
            return "light", 0.0
        if self.state == "stopping":
            if self.stop_mode == "emergency":
                return "stop_sign", 0.0
            left = self.stop_at_m - self.travelled_m - STOP_CAP_MARGIN_M
            return "stop_sign", float(np.sqrt(2.0 * STOP_DECEL_MPS2 * left)) if left > 0 else 0.0
        return None, float("inf")


class DeadlockTimeouts:
    """The reference agent's two escapes from a standstill that would never end.

    `light(prob, dt_s)` -> the light output to believe: after LIGHT_TIMEOUT_S above
    LIGHT_TIMEOUT_PROB it reads 0 for LIGHT_IGNORE_S. `force_forward(speed_mps, dt_s)` ->
    True while the car is to be pushed forward: after STUCK_AFTER_S slower than
    STUCK_SPEED_MPS (each second of driving takes 10 s off the count), for FORCE_FORWARD_S.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.stopped_s = 0.0
        self.forward_left_s = 0.0
        self.light_on_s = 0.0
        self.light_ignore_left_s = 0.0

    def light(self, prob: float, dt_s: float) -> float:
        self.light_on_s = self.light_on_s + dt_s if prob > LIGHT_TIMEOUT_PROB else 0.0
        if self.light_on_s > LIGHT_TIMEOUT_S:
            self.light_ignore_left_s, self.light_on_s = LIGHT_IGNORE_S, 0.0
        if self.light_ignore_left_s > 1e-9:
            self.light_ignore_left_s -= dt_s
            return 0.0
        return prob

    def force_forward(self, speed_mps: float, dt_s: float) -> bool:
        if abs(speed_mps) < STUCK_SPEED_MPS:
            self.stopped_s += dt_s
        else:
            self.stopped_s = max(0.0, self.stopped_s - 10.0 * dt_s)
        if self.stopped_s > STUCK_AFTER_S:
            self.forward_left_s, self.stopped_s = FORCE_FORWARD_S, 0.0
        if self.forward_left_s > 1e-9:   # (a float count of 20 Hz steps)
            self.forward_left_s -= dt_s
            return True
        return False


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
    forced_forward: bool = False       # pushed forward by the deadlock timeout (set by `act`)
    control: Control = field(default_factory=Control)   # set by `act`
    traffic: np.ndarray | None = None  # (3,) traffic probabilities used by `act` (set by the agent)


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
        self.rules = TrafficRules(stop_mode=config.stop_mode, ego_length=ego_length)
        self.timeouts = DeadlockTimeouts() if config.deadlock_timeouts else None
        self.steer_pid = PID(config.steer_kp, config.steer_ki, config.steer_kd)
        self.speed_pid = PID(config.speed_kp, config.speed_ki, config.speed_kd)
        self.last_perception_t: float | None = None
        self.last_record: StepRecord | None = None

    def reset(self) -> None:
        self.tracker.reset()
        self.rules.reset()
        if self.timeouts is not None:
            self.timeouts.reset()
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
        v_route = route_speed(waypoints_ego, self.params.v_max, cfg.curve_lat_acc_mps2)
        v0 = max(float(speed_mps), 0.0)
        lp = None
        reason = None
        if self.speed_rule == "none":
            s_p, s = (np.inf, np.inf), (np.inf, np.inf)
            v_d = v_route
        else:
            s1p, s2p = safe_distances(waypoints_ego, fc, self.ego_length, self.ego_width)
            s_p = (s1p, s2p)
            s = (float(apply_margin(s1p, cfg.s_bar_m)), float(apply_margin(s2p, cfg.s_bar_m)))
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
                free = max(d - cfg.s_bar_m, 0.0)
                v_d = 0.0 if free < REF_STOP_M else min(v_route, free / REF_HEADWAY_S)
        return StepRecord(t_s, det, fc, np.asarray(waypoints_ego, dtype=np.float64), s_p, s, lp,
                          v_route, float(v_d), reason, float(speed_mps))

    # ------------------------------------------------------------------ low level
    def act(self, record: StepRecord, traffic_probs: np.ndarray, speed_mps: float, dt_s: float) -> Control:
        """Control step (20 Hz): traffic rules, then PID on heading and on speed."""
        cfg = self.cfg
        light, stop = float(traffic_probs[0]), float(traffic_probs[1])
        if self.timeouts is not None:
            light = self.timeouts.light(light, dt_s)
        rule, v_cap = self.rules.step(light, stop, speed_mps, dt_s)
        reason = rule or record.plan_reason
        v_d = 0.0 if record.plan_reason is not None else min(record.v_plan, v_cap)
        steer = float(np.clip(self.steer_pid.step(heading_error(record.waypoints), dt_s), -1.0, 1.0))
        if v_cap == 0.0 or record.plan_reason is not None:
            # emergency stop (paper Section 3.3), or no safe speed profile exists (LP infeasible)
            throttle, brake = 0.0, 1.0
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
        forced = self.timeouts is not None and self.timeouts.force_forward(speed_mps, dt_s)
        if forced:   # over every rule: a stop sign that holds the car for a minute is a misreading too
            throttle, brake = FORCE_THROTTLE, 0.0
        record.v_desired = v_d
        record.stop_reason = reason
        record.forced_forward = forced
        record.control = Control(steer, throttle, brake)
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
    ) -> Control:
        """plan_speed + act in one call (perception and control at the same rate)."""
        return self.act(self.plan_speed(density_si, waypoints_ego, ego_xy, ego_yaw, speed_mps, t_s),
                        traffic_probs, speed_mps, dt_s)
