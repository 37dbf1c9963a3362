"""The ego vehicle: a kinematic bicycle model at 20 Hz with actuator limits.

State (x, y, yaw, v) in the world frame, box centre on the ground. The control is
mapped to a longitudinal acceleration and a front-wheel angle:
    a = throttle * ACCEL_MAX_MPS2 - brake * BRAKE_MAX_MPS2 - DRAG_PER_S * v
    delta follows steer * STEER_MAX_RAD at most STEER_RATE_RADPS
and integrated with the kinematic bicycle about the centre (Rajamani, Vehicle Dynamics, 2.3):
    beta = atan(l_r / (l_f + l_r) * tan delta)
    x' = v cos(yaw + beta),  y' = v sin(yaw + beta),  yaw' = v cos(beta) tan(delta) / (l_f + l_r)
Speed never goes negative (no reverse gear).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DT_S = 0.05                  # [s] one world step (20 Hz)
ACCEL_MAX_MPS2 = 3.5         # [m/s2] full throttle
BRAKE_MAX_MPS2 = 8.0         # [m/s2] full brake
DRAG_PER_S = 0.03            # [1/s] rolling + air drag, linearised
STEER_MAX_RAD = 0.6          # [rad] front wheel angle at steer = +-1
STEER_RATE_RADPS = 1.6       # [rad/s] how fast the wheel angle can change
JERK_MAX_MPS3 = 40.0         # [m/s3] how fast the acceleration can change
WHEELBASE_M = 2.7            # [m]
EGO_LENGTH_M, EGO_WIDTH_M, EGO_HEIGHT_M = 4.5, 1.9, 1.5


@dataclass
class Control:
    """What an agent commands: steer in [-1, 1] (> 0 turns left), throttle and brake in [0, 1]."""

    steer: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0

    def clipped(self) -> "Control":
        """A copy with each field clipped to its range (NaN -> 0)."""
        def c(v: float, lo: float) -> float:
            v = float(v)
            return 0.0 if not np.isfinite(v) else float(np.clip(v, lo, 1.0))
        return Control(c(self.steer, -1.0), c(self.throttle, 0.0), c(self.brake, 0.0))


@dataclass
class BicycleState:
    x: float
    y: float
    yaw_rad: float
    speed_mps: float = 0.0
    steer_rad: float = 0.0       # current front wheel angle
    accel_mps2: float = 0.0      # current longitudinal acceleration


def bicycle_step(state: BicycleState, control: Control, dt_s: float = DT_S) -> BicycleState:
    """One integration step of the kinematic bicycle with actuator limits; returns a new state."""
    c = control.clipped()
    target_delta = c.steer * STEER_MAX_RAD
    max_d = STEER_RATE_RADPS * dt_s
    delta = state.steer_rad + float(np.clip(target_delta - state.steer_rad, -max_d, max_d))
    target_a = c.throttle * ACCEL_MAX_MPS2 - c.brake * BRAKE_MAX_MPS2 - DRAG_PER_S * state.speed_mps
    max_j = JERK_MAX_MPS3 * dt_s
    a = state.accel_mps2 + float(np.clip(target_a - state.accel_mps2, -max_j, max_j))
    v = max(0.0, state.speed_mps + a * dt_s)
    v_mid = 0.5 * (state.speed_mps + v)
    lr = 0.5 * WHEELBASE_M
    beta = np.arctan(lr / WHEELBASE_M * np.tan(delta))
    yaw = state.yaw_rad + v_mid * np.cos(beta) * np.tan(delta) / WHEELBASE_M * dt_s
    yaw_mid = 0.5 * (state.yaw_rad + yaw)
    x = state.x + v_mid * np.cos(yaw_mid + beta) * dt_s
    y = state.y + v_mid * np.sin(yaw_mid + beta) * dt_s
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return BicycleState(float(x), float(y), float(yaw), float(v), float(delta), float(a if v > 0 else 0.0))
