"""The paper's desired-speed linear programme (Appendix B), two solvers.

Exactly as the appendix writes it ("paper" form), with v1 = v_d^1 at 0.5 s and
v2 = v_d^2 at 1 s as the variables:

    maximise    v1
    subject to  (v0 + v1) T                 <= s1
                (v0 + v1) T + (v1 + v2) T   <= s2
                |v1 - v0| T                 <= a_max
                |v2 - v1| T                 <= a_max
                0 <= v1 <= v_max,  0 <= v2 <= v_max

T = 0.5 s, a_max = 1.0, v_max = 6.5 m/s (Table 6 prints 1.0 m/s and 6.5 m/s^2: we read v_max in
m/s and a_max as the bare bound of the paper form, docs/DESIGN.md section 9); s1, s2 [m] are the
safe distances after the margin s_bar = 2 m (`safe_distance.apply_margin`, applied by the caller: the LP
never sees it). The safety factor f of the appendix makes v_max = 6.5 / f and s_bar = 2 f
(`driving.config.DrivingConfig`).

What the units imply. (v0 + v1) T is twice the distance covered in one step at a speed
ramping from v0 to v1 (the trapezoid is (v0 + v1) T / 2), so the paper's distance
constraints are conservative by a factor of two. |v1 - v0| T has units of metres, so
a_max bounds a distance, not an acceleration: the speed may change by a_max / T = 2 m/s
per 0.5 s step, an acceleration of a_max / T^2 = 4 m/s^2. The paper form is therefore
the dimensionally consistent LP with acceleration a_max / T^2 and safe distances halved.

The "consistent" form reads the same symbols with their physical units:

    (v0 + v1) T / 2 <= s1;  (v0 + v1) T / 2 + (v1 + v2) T / 2 <= s2;
    |v1 - v0| <= a_max T;   |v2 - v1| <= a_max T       (a_max in m/s^2)

With a_max = 1.0 m/s^2 this is a much gentler car (0.5 m/s per step); pass
`LPParams(a_max=4.0)` to it for the paper's acceleration with trapezoid distances.

Both forms are LP(c, D): c (v0 + v1) T <= s1, c (v0 + 2 v1 + v2) T <= s2,
|v1 - v0| <= D, |v2 - v1| <= D, with (c, D) = (1, a_max / T) or (1/2, a_max T).

Closed form. Write S1 = s1 / (c T), S2 = s2 / (c T). For a fixed v1 the constraints on
v2 are max(0, v1 - D) <= v2 <= min(v_max, v1 + D, S2 - v0 - 2 v1); that interval is
non-empty exactly when v1 <= (S2 - v0) / 2 and v1 <= (S2 - v0 + D) / 3 (the other
pairs hold whenever 0 <= v1 <= v_max). So the feasible v1 form the interval

    lower = max(0, v0 - D)
    upper = min(S1 - v0, v0 + D, v_max, (S2 - v0) / 2, (S2 - v0 + D) / 3)

and the LP is feasible iff lower <= upper, with v1* = upper. (v2 is not unique; we
return the largest feasible one.) Infeasible means no speed profile keeps the car
within s1 and s2 while respecting the speed-change limit, e.g. v0 too high to stop:
the caller brakes (`LPResult.feasible = False, v1 = 0`).

This module sees numbers, not actors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

T_S = 0.5          # [s] step of the LP (two steps: 0.5 s and 1 s)
A_MAX = 1.0        # paper: bounds |v1 - v0| T (so in metres in the paper form)
V_MAX_MPS = 6.5    # [m/s] the one speed limit: the LP's, and the controller's speed from the waypoints
FEAS_TOL = 1e-9    # slack in lower <= upper, for round-off only

Form = Literal["paper", "consistent"]
Solver = Literal["closed", "cvxpy"]


@dataclass(frozen=True)
class LPParams:
    """Constants of the LP. Defaults are the paper's (safety factor 1)."""

    T: float = T_S              # [s] step duration
    a_max: float = A_MAX        # paper form: |dv| T <= a_max; consistent form: [m/s^2]
    v_max: float = V_MAX_MPS    # [m/s]

    def __post_init__(self):
        if not (self.T > 0 and self.a_max >= 0 and self.v_max > 0):
            raise ValueError(f"LPParams need T > 0, a_max >= 0, v_max > 0; got {self}")
        # (c T, D, v_max) per form, computed once: the closed form runs every control step.
        fast = {f: (self.coefficients(f)[0] * self.T, self.coefficients(f)[1], self.v_max)
                for f in ("paper", "consistent")}
        object.__setattr__(self, "_fast", fast)

    def coefficients(self, form: Form = "paper") -> tuple[float, float]:
        """(c, D): distance factor and the bound on the speed change per step [m/s]."""
        if form == "paper":
            return 1.0, self.a_max / self.T
        if form == "consistent":
            return 0.5, self.a_max * self.T
        raise ValueError(f"form must be 'paper' or 'consistent', got {form!r}")


class LPResult(NamedTuple):
    """The LP's answer (a NamedTuple: cheap to build in the 20 Hz loop)."""

    v1: float        # [m/s] desired speed at 0.5 s (0 when infeasible: brake)
    v2: float        # [m/s] desired speed at 1 s (one optimal choice; 0 when infeasible)
    feasible: bool


def _closed(v0: float, s1: float, s2: float, params: LPParams, form: Form) -> LPResult:
    """The closed form of the module docstring, written with plain comparisons: this runs every
    control step and min()/max() calls cost more than the arithmetic (`closed_form_batch` is
    the same formula vectorised and easier to read)."""
    try:
        cT, D, v_max = params._fast[form]
    except KeyError:
        raise ValueError(f"form must be 'paper' or 'consistent', got {form!r}") from None
    S2v = s2 / cT - v0                      # S2 - v0
    upper = s1 / cT - v0                    # S1 - v0
    if v0 + D < upper:
        upper = v0 + D
    if v_max < upper:
        upper = v_max
    if 0.5 * S2v < upper:
        upper = 0.5 * S2v
    if (S2v + D) / 3.0 < upper:
        upper = (S2v + D) / 3.0
    lower = v0 - D if v0 > D else 0.0       # max(0, v0 - D)
    if lower > upper + FEAS_TOL:
        return LPResult(0.0, 0.0, False)
    v1 = upper if upper > lower else lower  # equal up to FEAS_TOL
    v2 = S2v - 2.0 * v1                     # the largest feasible v2: min(S2 - v0 - 2 v1, v1 + D, v_max) ...
    if v1 + D < v2:
        v2 = v1 + D
    if v_max < v2:
        v2 = v_max
    if v2 < v1 - D:                         # ... then max(., v1 - D, 0)
        v2 = v1 - D
    if v2 < 0.0:
        v2 = 0.0
    return LPResult(v1, v2, True)


def closed_form_batch(
    v0: np.ndarray, s1: np.ndarray, s2: np.ndarray, params: LPParams = LPParams(), form: Form = "paper"
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised closed form: arrays of equal shape. Returns (v1, feasible); v1 = 0 where infeasible."""
    c, D = params.coefficients(form)
    cT = c * params.T
    v0, S1, S2 = np.asarray(v0, float), np.asarray(s1, float) / cT, np.asarray(s2, float) / cT
    lower = np.maximum(0.0, v0 - D)
    upper = np.minimum.reduce(
        [S1 - v0, v0 + D, np.full_like(v0, params.v_max), 0.5 * (S2 - v0), (S2 - v0 + D) / 3.0]
    )
    feasible = lower <= upper + FEAS_TOL
    return np.where(feasible, np.maximum(upper, lower), 0.0), feasible


_CVXPY_CACHE: dict = {}


def build_cvxpy(params: LPParams = LPParams(), form: Form = "paper"):
    """The LP in cvxpy, written as the appendix writes it; v0, s1, s2 are `cp.Parameter`s.

    DPP-compliant, so cvxpy canonicalises it once and each solve only re-fills numbers.
    Returns (problem, (v0, s1, s2) parameters, (v1, v2) variables). Cached per params/form.
    """
    key = (params, form)
    if key in _CVXPY_CACHE:
        return _CVXPY_CACHE[key]
    import cvxpy as cp

    T, a_max, v_max = params.T, params.a_max, params.v_max
    v0, s1, s2 = cp.Parameter(name="v0"), cp.Parameter(name="s1"), cp.Parameter(name="s2")
    v1, v2 = cp.Variable(name="v1"), cp.Variable(name="v2")
    if form == "paper":
        constraints = [
            (v0 + v1) * T <= s1,
            (v0 + v1) * T + (v1 + v2) * T <= s2,
            cp.abs(v1 - v0) * T <= a_max,
            cp.abs(v2 - v1) * T <= a_max,
        ]
    elif form == "consistent":
        constraints = [
            (v0 + v1) * T / 2 <= s1,
            (v0 + v1) * T / 2 + (v1 + v2) * T / 2 <= s2,
            cp.abs(v1 - v0) <= a_max * T,
            cp.abs(v2 - v1) <= a_max * T,
        ]
    else:
        raise ValueError(f"form must be 'paper' or 'consistent', got {form!r}")
    constraints += [v1 >= 0, v1 <= v_max, v2 >= 0, v2 <= v_max]
    problem = cp.Problem(cp.Maximize(v1), constraints)
    assert problem.is_dpp(), "the LP must be DPP so that it is canonicalised once"
    _CVXPY_CACHE[key] = (problem, (v0, s1, s2), (v1, v2))
    return _CVXPY_CACHE[key]


def _cvxpy(v0: float, s1: float, s2: float, params: LPParams, form: Form, cvxpy_solver: str) -> LPResult:
    problem, (p0, p1, p2), (v1, v2) = build_cvxpy(params, form)
    p0.value, p1.value, p2.value = v0, s1, s2
    problem.solve(solver=cvxpy_solver)
    if problem.status in ("optimal", "optimal_inaccurate"):
        return LPResult(float(v1.value), float(v2.value), True)
    if problem.status in ("infeasible", "infeasible_inaccurate"):
        return LPResult(0.0, 0.0, False)
    raise RuntimeError(f"cvxpy returned status {problem.status!r} for v0={v0}, s1={s1}, s2={s2}")


def desired_speed(
    v0: float,
    s1: float,
    s2: float,
    params: LPParams = LPParams(),
    solver: Solver = "closed",
    form: Form = "paper",
    cvxpy_solver: str = "CLARABEL",
) -> LPResult:
    """Solve the LP for the current speed v0 [m/s] and safe distances s1, s2 [m] (after s_bar).

    solver="closed": the exact closed form (module docstring), about a microsecond.
    solver="cvxpy": the readable cvxpy programme (DPP, built once), about a millisecond.
    Infeasible -> LPResult(0, 0, feasible=False): the car brakes.
    """
    v0, s1, s2 = float(v0), float(s1), float(s2)
    if not math.isfinite(v0 + s1 + s2):  # inf or nan in any of them
        raise ValueError(f"v0, s1, s2 must be finite numbers, got {v0}, {s1}, {s2}")
    if solver == "closed":
        return _closed(v0, s1, s2, params, form)
    if solver == "cvxpy":
        return _cvxpy(v0, s1, s2, params, form, cvxpy_solver)
    raise ValueError(f"solver must be 'closed' or 'cvxpy', got {solver!r}")


def violations(v0: float, v1: float, v2: float, s1: float, s2: float, params: LPParams = LPParams(),
               form: Form = "paper") -> np.ndarray:
    """Amount by which (v1, v2) violates each of the 8 scalar constraints (<= 0 when satisfied)."""
    c, D = params.coefficients(form)
    cT = c * params.T
    return np.array([
        cT * (v0 + v1) - s1,
        cT * (v0 + 2 * v1 + v2) - s2,
        abs(v1 - v0) - D,
        abs(v2 - v1) - D,
        -v1, v1 - params.v_max,
        -v2, v2 - params.v_max,
    ])
