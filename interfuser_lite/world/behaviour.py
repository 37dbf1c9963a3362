"""Driver behaviour as functions: the Intelligent Driver Model (Treiber, Hennecke, Helbing 2000).

    a = a_max [1 - (v / v0)^delta - (s*(v, dv) / s)^2],
    s*(v, dv) = s0 + max(0, v T + v dv / (2 sqrt(a_max b)))

v speed, v0 desired speed, s gap to the leader (bumper to bumper), dv = v - v_leader
(closing speed). Vectorised over actors: every argument broadcasts. A gap of inf
means free road. The free-road term is clipped so a car above v0 brakes gently.
"""
from __future__ import annotations

import numpy as np

IDM_A_MAX = 1.5      # [m/s2] maximum acceleration
IDM_B = 2.5          # [m/s2] comfortable deceleration
IDM_T_S = 1.5        # [s] desired time headway
IDM_S0_M = 2.0       # [m] jam distance
IDM_DELTA = 4.0
DECEL_LIMIT_MPS2 = 9.0   # [m/s2] physical braking limit


def idm_acceleration(v: np.ndarray, v0: np.ndarray, gap: np.ndarray, dv: np.ndarray,
                     a_max: float = IDM_A_MAX, b: float = IDM_B, t_headway: float = IDM_T_S,
                     s0: float = IDM_S0_M) -> np.ndarray:
    """IDM acceleration [m/s2]; v, v0 [m/s] (v0 > 0), gap [m], dv [m/s]; arrays broadcast."""
    v = np.asarray(v, float)
    v0 = np.maximum(np.asarray(v0, float), 0.1)
    gap = np.maximum(np.asarray(gap, float), 0.05)
    free = 1.0 - np.minimum((v / v0) ** IDM_DELTA, 3.0)
    s_star = s0 + np.maximum(0.0, v * t_headway + v * np.asarray(dv, float) / (2.0 * np.sqrt(a_max * b)))
    interact = np.where(np.isfinite(gap), (s_star / gap) ** 2, 0.0)
    return np.clip(a_max * (free - interact), -DECEL_LIMIT_MPS2, a_max)


def stopping_distance(v: float, decel: float = IDM_B) -> float:
    """Distance [m] to stop from v [m/s] at a constant deceleration [m/s2]."""
    return v * v / (2.0 * decel)
