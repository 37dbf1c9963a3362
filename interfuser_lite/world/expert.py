"""The privileged expert autopilot, and the naive floor agent.

The expert reads the `Scene` (every actor, every light) and decides in three parts:
1. Steering: pure pursuit (Coulter 1992) on the dense route path, lookahead
   clip(2.5 + 0.4 v, 3, 10) m: delta = atan(2 L sin(alpha) / l_d).
2. A target speed: CRUISE_MPS, lowered ahead of curves so that the lateral acceleration
   stays under LAT_ACCEL_MPS2 (braking at BRAKE_PLAN_MPS2 towards each curve point).
3. The nearest obstacle on the path, fed to IDM (which keeps the time gap):
   - a red or yellow light ahead (yellow only if it can still stop at COMFORT_MPS2),
   - a stop sign not yet served (full stop at the line, then go),
   - any actor whose constant-velocity forecast (0..HORIZON_S) enters the path's
     corridor ahead, at the distance where it enters, with its speed along the path.
The acceleration is mapped to throttle / brake by inverting the vehicle model.

The naive agent follows the route path with the same steering at a constant
NAIVE_SPEED_MPS and ignores everything else: the floor of every table.

`NoisyExpert` is the expert with injected steering perturbations, for data collection
only (recovery data, after the noise injection of Codevilla et al. 2018, "End-to-end
driving via conditional imitation learning"): now and then a steering offset is added for
a moment, the car drifts off the lane centre, and the expert steers it back. The labels of
those frames are still the route's lane centre seen from where the car is, so the model
learns how to return to the route - what a policy trained on clean driving never sees and
needs after its own first error (compounding error, Ross et al. 2011).
Two kinds of perturbation (`NOISE_MODES`):
- "offset": the offset is added to the expert's live command, so the expert fights it at
  once and the car drifts at most about 1 m;
- "lapse": a lapse of attention - the steering is held at the expert's command at the
  onset plus the offset, uncorrected until the lapse ends, so the car drifts 2-5 m (into
  the next lane, onto the shoulder) and the expert then steers it back. A learned driver
  that leaves its lane by 2-3 m in a turn needs these frames: after "offset" data it keeps
  driving parallel to its lane (datasets/README.md).
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.agent_api import PRIVILEGED, Observation
from interfuser_lite.world.behaviour import idm_acceleration, stopping_distance
from interfuser_lite.world.scene import RED, YELLOW, Scene
from interfuser_lite.world.vehicle import (
    ACCEL_MAX_MPS2,
    BRAKE_MAX_MPS2,
    DRAG_PER_S,
    DT_S,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    STEER_MAX_RAD,
    WHEELBASE_M,
    Control,
)

CRUISE_MPS = 7.5          # [m/s] (27 km/h, a town speed)
LAT_ACCEL_MPS2 = 2.0      # [m/s2] in curves
BRAKE_PLAN_MPS2 = 2.0     # [m/s2] planned deceleration towards a slower point
COMFORT_MPS2 = 3.5        # [m/s2] stop for a yellow light if this suffices
HORIZON_S = 4.0           # [s] actor forecasts
FORECAST_STEP_S = 0.25   # [s] fine enough that a crossing car (8 m/s) cannot skip the corridor
LOOKAHEAD_PATH_M = 45.0   # [m] obstacles searched this far along the path
CORRIDOR_MARGIN_M = 0.45  # [m] beyond the ego's half width
REACH_SLACK_M = 12.0      # [m] a forecast intrusion counts if the ego could be there by then (+ slack)
REACH_SPEED_MPS = 4.0     # [m/s] floor of the ego speed in that test, so slowing down does not hide it
EXPERT_T_S = 1.2          # [s] time gap kept to a leader
EXPERT_A_MAX_MPS2 = 2.0   # [m/s2] the expert's IDM acceleration (traffic's: behaviour.IDM_A_MAX)
EXPERT_B_MPS2 = 3.0       # [m/s2] the expert's IDM comfortable deceleration (traffic's: behaviour.IDM_B)
EXPERT_S0_M = 3.0         # [m] standstill gap to an actor
LINE_S0_M = 0.8           # [m] standstill gap to a stop line
NAIVE_SPEED_MPS = 6.0     # [m/s]


def pure_pursuit_steer(path: np.ndarray, xy: np.ndarray, yaw: float, speed: float) -> float:
    """Steer command in [-1, 1] towards the path point one lookahead ahead. path (N, 2) [m] world."""
    if len(path) < 2:
        return 0.0
    ld = float(np.clip(2.5 + 0.4 * speed, 3.0, 10.0))
    d = np.linalg.norm(path - xy, axis=1)
    i0 = int(np.argmin(d[: min(len(d), 60)]))
    ahead = np.nonzero(d[i0:] >= ld)[0]
    target = path[i0 + ahead[0]] if len(ahead) else path[-1]
    dx, dy = target - xy
    alpha = np.arctan2(dy, dx) - yaw
    alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
    delta = np.arctan2(2.0 * WHEELBASE_M * np.sin(alpha), max(np.hypot(dx, dy), 1e-3))
    return float(np.clip(delta / STEER_MAX_RAD, -1.0, 1.0))


def accel_to_control(accel: float, speed: float, steer: float) -> Control:
    """Invert the actuator model of vehicle.py: throttle or brake that yields accel [m/s2]."""
    a = accel + DRAG_PER_S * speed
    if a >= 0.0:
        return Control(steer, float(np.clip(a / ACCEL_MAX_MPS2, 0.0, 1.0)), 0.0)
    return Control(steer, 0.0, float(np.clip(-a / BRAKE_MAX_MPS2, 0.0, 1.0)))


def curve_speed_limit(path: np.ndarray, v_cruise: float = CRUISE_MPS) -> float:
    """Speed [m/s] allowed now so that every upcoming curve point (first ~40 m) is taken at
    sqrt(LAT_ACCEL / kappa), braking at BRAKE_PLAN_MPS2 on the way."""
    p = path[: 80: 2]
    if len(p) < 4:
        return v_cruise
    seg = np.diff(p, axis=0)
    h = np.arctan2(seg[:, 1], seg[:, 0])
    dh = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
    ds = np.maximum(np.linalg.norm(seg[1:], axis=1), 1e-3)
    kappa = dh / ds
    v_pt = np.sqrt(LAT_ACCEL_MPS2 / np.maximum(kappa, 1e-4))
    dist = np.cumsum(ds)
    allowed = np.sqrt(np.minimum(v_pt, v_cruise) ** 2 + 2 * BRAKE_PLAN_MPS2 * dist)
    return float(min(v_cruise, allowed.min()))


def path_obstacle(scene: Scene, path: np.ndarray, speed: float) -> tuple[float, float]:
    """(gap [m] from the ego front, obstacle speed along the path [m/s]) of the nearest actor
    predicted to be in the path corridor ahead; (inf, 0) if none."""
    ego = scene.ego
    if len(path) < 3 or not scene.actors:
        return np.inf, 0.0
    n = min(len(path), int(LOOKAHEAD_PATH_M / 0.5))
    p = path[:n:2]                                   # ~1 m spacing
    seg = np.diff(p, axis=0)
    if len(seg) == 0:
        return np.inf, 0.0
    seg = np.vstack([seg, seg[-1:]])
    ph = np.arctan2(seg[:, 1], seg[:, 0])
    ps = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    c, s = np.cos(ego.yaw_rad), np.sin(ego.yaw_rad)
    acts = [a for a in scene.actors if abs(a.x - ego.x) < 60 and abs(a.y - ego.y) < 60]
    if not acts:
        return np.inf, 0.0
    A = np.array([[a.x, a.y, a.yaw_rad, a.speed_mps, a.length, a.width] for a in acts])
    rel = A[:, :2] - [ego.x, ego.y]
    fwd = rel @ [c, s]
    keep = fwd > -1.0                                 # ignore actors behind the ego
    A = A[keep]
    if len(A) == 0:
        return np.inf, 0.0
    # standing actors need no forecast; and only actors that can reach the path matter
    reach_m = A[:, 3] * HORIZON_S + 8.0
    lo, hi = p.min(0), p.max(0)
    near = np.all((A[:, :2] > lo - reach_m[:, None]) & (A[:, :2] < hi + reach_m[:, None]), axis=1)
    A = A[near]
    if len(A) == 0:
        return np.inf, 0.0
    t = np.arange(0.0, HORIZON_S + 1e-9, FORECAST_STEP_S)
    moving = A[:, 3] > 0.2
    A = np.concatenate([A[moving], A[~moving]])
    n_mov = int(moving.sum())
    vel = A[:, 3:4] * np.stack([np.cos(A[:, 2]), np.sin(A[:, 2])], axis=1)          # (K, 2)
    fut = np.repeat(A[:, None, :2], len(t), axis=1)                                  # (K, T, 2)
    fut[:n_mov] += vel[:n_mov, None, :] * t[None, :, None]
    d2 = np.full((len(A), len(t), len(p)), np.inf)
    d2[:n_mov] = ((fut[:n_mov, :, None, :] - p[None, None, :, :]) ** 2).sum(-1)      # (K_mov, T, P)
    d2[n_mov:, 0] = ((A[n_mov:, None, :2] - p[None, :, :]) ** 2).sum(-1)              # standing: t = 0 only
    j = np.argmin(d2, axis=2)                                                        # (K, T)
    dmin = np.sqrt(np.take_along_axis(d2, j[..., None], axis=2)[..., 0])
    rel_h = A[:, 2:3] - ph[j]
    half_extent = np.abs(0.5 * A[:, 4:5] * np.sin(rel_h)) + np.abs(0.5 * A[:, 5:6] * np.cos(rel_h))
    inside = dmin < 0.5 * EGO_WIDTH_M + half_extent + CORRIDOR_MARGIN_M
    reach = ps[j] <= max(speed, REACH_SPEED_MPS) * t[None, :] + REACH_SLACK_M
    hit = inside & reach
    if not hit.any():
        return np.inf, 0.0
    along = np.abs(0.5 * A[:, 4:5] * np.cos(rel_h)) + np.abs(0.5 * A[:, 5:6] * np.sin(rel_h))
    gap = ps[j] - 0.5 * EGO_LENGTH_M - along
    gap = np.where(hit, gap, np.inf)
    k, ti = np.unravel_index(np.argmin(gap), gap.shape)
    v_along = max(0.0, float(A[k, 3] * np.cos(rel_h[k, ti]))) if ti == 0 else 0.0
    return float(gap[k, ti]), v_along


class ExpertAgent:
    """The privileged autopilot (see module docstring). observation_kind = "privileged"."""

    observation_kind = PRIVILEGED

    def __init__(self, cruise_mps: float = CRUISE_MPS):
        self.cruise_mps = cruise_mps
        self.route = None
        self.last_reason = "cruise"

    def reset(self, route) -> None:
        self.route = route
        self.last_reason = "cruise"

    def target_acceleration(self, scene: Scene) -> float:
        """The IDM acceleration [m/s2] towards the nearest reason to slow down."""
        ego, path = scene.ego, scene.route_path
        v = ego.speed_mps
        v_target = curve_speed_limit(path, self.cruise_mps)
        hl = 0.5 * EGO_LENGTH_M
        gap, v_obs, reason = np.inf, 0.0, "cruise"
        tr = scene.ego_traffic
        if tr.light_state in (RED, YELLOW):
            d_line = tr.light_distance_m - hl
            must = tr.light_state == RED or d_line > stopping_distance(v, COMFORT_MPS2)
            if must and d_line > -0.5:
                gap, v_obs, reason = max(d_line - LINE_S0_M, 0.05), 0.0, f"light_{tr.light_state}"
        if tr.stop_sign_ahead:
            d_line = tr.stop_sign_distance_m - hl - LINE_S0_M
            if d_line < gap:
                gap, v_obs, reason = max(d_line, 0.05), 0.0, "stop_sign"
        g_a, v_a = path_obstacle(scene, path, v)
        g_a -= EXPERT_S0_M - LINE_S0_M  # an actor needs more room than a line
        if g_a < gap:
            gap, v_obs, reason = g_a, v_a, "actor"
        self.last_reason = reason
        a = idm_acceleration(v, max(v_target, 0.5), max(gap, 0.05), v - v_obs, a_max=EXPERT_A_MAX_MPS2,
                             b=EXPERT_B_MPS2, t_headway=EXPERT_T_S, s0=LINE_S0_M)
        if gap < 0.3 and v < 0.5:
            a = -BRAKE_MAX_MPS2   # hold still at the line
        return float(a)

    def run_step(self, obs: Observation) -> Control:
        scene = obs.scene
        if scene is None:
            raise ValueError("ExpertAgent is privileged: the observation must carry a scene")
        ego = scene.ego
        steer = pure_pursuit_steer(scene.route_path, ego.xy, ego.yaw_rad, ego.speed_mps)
        return accel_to_control(self.target_acceleration(scene), ego.speed_mps, steer)


class NaiveAgent:
    """Keeps its lane along the route at a constant 6 m/s and ignores everything else."""

    observation_kind = PRIVILEGED

    def __init__(self, speed_mps: float = NAIVE_SPEED_MPS):
        self.speed_mps = speed_mps

    def reset(self, route) -> None:
        pass

    def run_step(self, obs: Observation) -> Control:
        scene = obs.scene
        if scene is None:
            raise ValueError("NaiveAgent reads the route path from the scene")
        ego = scene.ego
        steer = pure_pursuit_steer(scene.route_path, ego.xy, ego.yaw_rad, ego.speed_mps)
        a = float(np.clip(2.0 * (self.speed_mps - ego.speed_mps), -BRAKE_MAX_MPS2, ACCEL_MAX_MPS2))
        return accel_to_control(a, ego.speed_mps, steer)


NOISE_MODES = ("offset", "lapse")
# Per mode: (offset range [fraction of full lock], duration range [s]) of one perturbation.
# A lapse holds the wheel, so a small offset already drifts far: 0.03-0.15 for 0.5-1.5 s
# reaches 1 m in about 11 % and 2 m in about 4 % of the driving time (max ~5 m; six short
# routes of town01-02), where "offset" stays below 1.05 m.
NOISE_PERTURBATION = {"offset": ((0.1, 0.35), (0.5, 1.2)), "lapse": ((0.03, 0.15), (0.5, 1.5))}
NOISE_MIN_SPEED_MPS = 2.0          # [m/s] no perturbation while (nearly) standing


class NoisyExpert(ExpertAgent):
    """The expert with occasional steering perturbations (see the module docstring).

    rate_hz: perturbations started per second of driving, on average (0 = the clean expert).
    seed: the perturbations' random stream, so a data set stays a function of its seed.
    mode: "offset" (added to the expert's live steering) or "lapse" (the steering held at
        the onset's command plus the offset); see the module docstring.
    `perturbed` is True while a perturbation acts (the frame's control is not the expert's).
    """

    def __init__(self, rate_hz: float, seed: int, mode: str = "offset"):
        super().__init__()
        if rate_hz < 0:
            raise ValueError(f"rate_hz must be >= 0, got {rate_hz}")
        if mode not in NOISE_MODES:
            raise ValueError(f"recovery noise mode must be one of {NOISE_MODES}, got {mode!r}")
        self.rate_hz = float(rate_hz)
        self.seed = int(seed)
        self.mode = mode

    def reset(self, route) -> None:
        super().reset(route)
        self._rng = np.random.default_rng([self.seed, 0x5EE5])
        self._offset, self._until_s, self._held = 0.0, -1.0, 0.0
        self.perturbed = False

    def run_step(self, obs: Observation) -> Control:
        c = super().run_step(obs)
        t = float(obs.t_s)
        if t >= self._until_s:
            self._offset = 0.0
            start_p = self.rate_hz * DT_S
            if obs.speed_mps > NOISE_MIN_SPEED_MPS and self._rng.random() < start_p:
                (lo, hi), duration = NOISE_PERTURBATION[self.mode]
                self._offset = float(self._rng.choice([-1.0, 1.0]) * self._rng.uniform(lo, hi))
                self._until_s = t + float(self._rng.uniform(*duration))
                self._held = c.steer
        self.perturbed = self._offset != 0.0
        base = self._held if self.perturbed and self.mode == "lapse" else c.steer
        return Control(float(np.clip(base + self._offset, -1.0, 1.0)), c.throttle, c.brake)
