"""Lesson 09's checks (interfuser_lite.checks.lesson09): each passes the reference, reports the stub as not
attempted, and fails plausible wrong answers with its intended message.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
"""
from __future__ import annotations

import numpy as np

from interfuser_lite import safety
from interfuser_lite.checks import lesson09
from interfuser_lite.safety_lp import LPParams, desired_speed


# ---------------------------------------------------------------- safe distances
def _safe_distances(waypoints, boxes_t1, boxes_t2, s_bar=2.0, ego_length=4.5, ego_width=1.9, kind="ok"):
    arc, xy, yaw = safety.sample_path(waypoints)
    ego = np.column_stack([xy, yaw, np.full_like(yaw, ego_length), np.full_like(yaw, ego_width)])
    out = []
    for boxes in (boxes_t2, boxes_t1) if kind == "swapped" else (boxes_t1, boxes_t2):
        blocked = safety.boxes_overlap(ego, boxes).any(axis=1) if len(boxes) else np.zeros(len(arc), bool)
        if not blocked.any():
            s = np.inf if kind == "inf" else arc[-1]
        else:
            first = int(np.argmax(blocked))
            s = arc[first] if kind == "first_hit" else (0.0 if first == 0 else arc[first - 1])
        if kind == "no_margin":
            out.append(float(s))
        elif kind == "no_clip":
            out.append(float(s - s_bar))
        else:
            out.append(float(max(s - s_bar, 0.0)))
    return tuple(out)


def _sd(kind):
    return lambda *a, **k: _safe_distances(*a, **k, kind=kind)


# ---------------------------------------------------------------- the LP in cvxpy
def _build_lp(T=0.5, a_max=1.0, v_max=6.5, kind="ok"):
    import cvxpy as cp

    v0, s1, s2 = cp.Parameter(), cp.Parameter(), cp.Parameter()
    v1, v2 = cp.Variable(), cp.Variable()
    second = (v1 + v2) * T <= s2 if kind == "no_first_step" else (v0 + v1) * T + (v1 + v2) * T <= s2
    cons = [(v0 + v1) * T <= s1, second, cp.abs(v2 - v1) * T <= a_max, v1 >= 0, v1 <= v_max, v2 >= 0, v2 <= v_max]
    if kind != "no_dv1":
        cons.append(cp.abs(v1 - v0) * T <= a_max)
    objective = {"max_v2": cp.Maximize(v2), "min_v1": cp.Minimize(v1)}.get(kind, cp.Maximize(v1))
    if kind == "not_dpp":
        cons[0] = (v0 + v1) * s1 <= s1 * s1  # parameters times parameters
    return cp.Problem(objective, cons), (v0, s1, s2), (v1, v2)


def _bl(kind):
    return lambda **k: _build_lp(**k, kind=kind)


# ---------------------------------------------------------------- the closed form
def _closed_form(v0, s1, s2, T=0.5, a_max=1.0, v_max=6.5, kind="ok"):
    D = a_max if kind == "D_is_a_max" else a_max / T
    S1, S2 = s1 / T, s2 / T
    terms = [S1 - v0, v0 + D, v_max, (S2 - v0) / 2]
    if kind != "no_third":
        terms.append((S2 - v0 + D) / 3)
    upper = min(terms)
    lower = 0.0 if kind == "no_lower" else max(0.0, v0 - D)
    if lower > upper + 1e-9:
        return 0.0, False
    if kind == "upper_when_infeasible":
        return upper, True
    return max(upper, lower), True


def _cf(kind):
    return lambda *a, **k: _closed_form(*a, **k, kind=kind)


def _cf_reference(v0, s1, s2, T=0.5, a_max=1.0, v_max=6.5):
    r = desired_speed(v0, s1, s2, LPParams(T=T, a_max=a_max, v_max=v_max))
    return r.v1, r.feasible


CASES = {
    "safe_distances": (_sd("ok"), [
        (_sd("first_hit"), "wrong_values", "last FREE sample"),
        (_sd("no_margin"), "wrong_values", "margin is missing"),
        (_sd("no_clip"), "wrong_values", "clipped at zero"),
        (_sd("swapped"), "wrong_values", "swapped"),
        (_sd("inf"), "wrong_values", "not infinity"),
    ]),
    "build_lp": (lambda **k: __import__("interfuser_lite.safety_lp", fromlist=["x"]).build_cvxpy(LPParams(**k)), [
        (_bl("no_first_step"), "wrong_values", "lost its first step"),
        (_bl("no_dv1"), "wrong_values", "|v1 - v0| T <= a_max, is missing"),
        (_bl("max_v2"), "wrong_values", "other than v1"),
        (_bl("min_v1"), "wrong_values", "minimises"),
        (_bl("not_dpp"), "wrong_values", "not DPP"),
    ]),
    "closed_form": (_cf_reference, [
        (_cf("no_third"), "wrong_values", "(S2 - v0 + D) / 3 term is missing"),
        (_cf("D_is_a_max"), "wrong_values", "D = a_max / T"),
        (_cf("no_lower"), "wrong_values", "lower bound max(0, v0 - D)"),
    ]),
}


def test_scenes_cover_blocked_free_and_overlapping_paths():
    s = np.array([safety.safe_distances(wp, (b1, b2)) for wp, b1, b2, _ in lesson09._scenes()])
    assert (s == 0).any() and (s >= 19.9).any() and ((s > 0) & (s < 19.9)).any()


def test_lp_instances_mix_feasible_and_infeasible():
    from interfuser_lite.safety_lp import closed_form_batch

    inst = lesson09._instances()
    _, feasible = closed_form_batch(inst[:, 0], inst[:, 1], inst[:, 2])
    assert 0.2 < feasible.mean() < 0.9
