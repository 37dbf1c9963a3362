"""Lesson 09's checks (interfuser_lite.checks.lesson09): each passes the reference, reports the stub as not
attempted, and fails plausible wrong answers with its intended message.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
Below them, one test per diagnosed mistake (the rows of docs/CHECKS.md): it feeds the check that
wrong answer and asserts the outcome and the mistake its "Likely mistake" line names.
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed as _likely  # the shared diagnosis assertion

from interfuser_lite.checks import lesson09
from interfuser_lite.driving import safe_distance, safety_lp
from interfuser_lite.driving.safety_lp import LPParams, desired_speed


# ---------------------------------------------------------------- safe distances
def _safe_distances(waypoints, boxes_t1, boxes_t2, s_bar=2.0, ego_length=4.5, ego_width=1.9, kind="ok"):
    arc, xy, yaw = safe_distance.sample_path(waypoints)
    ego = np.column_stack([xy, yaw, np.full_like(yaw, ego_length), np.full_like(yaw, ego_width)])
    out = []
    for boxes in (boxes_t2, boxes_t1) if kind == "swapped" else (boxes_t1, boxes_t2):
        blocked = safe_distance.boxes_overlap(ego, boxes).any(axis=1) if len(boxes) else np.zeros(len(arc), bool)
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
    """The lesson's programme as a learner writes it, with the mistake `kind`."""
    import cvxpy as cp

    v0, s1, s2 = cp.Parameter(), cp.Parameter(), cp.Parameter()
    v1, v2 = cp.Variable(), cp.Variable()
    c = 0.5 if kind == "halved" else 1.0
    second = (v1 + v2) * T <= s2 if kind == "no_first_step" else c * (v0 + v1) * T + c * (v1 + v2) * T <= s2
    dv_T = 1.0 if kind == "no_T_in_dv" else T
    cons = [second, cp.abs(v2 - v1) * dv_T <= a_max, v1 >= 0, v1 <= v_max]
    if kind != "no_dist1":
        cons.append(c * (v0 + v1) * T <= s1)
    if kind != "no_dv1":
        cons.append(cp.abs(v1 - v0) * dv_T <= a_max)
    if kind != "no_v2_bounds":
        cons += [v2 >= 0, v2 <= v_max]
    objective = {"max_v2": cp.Maximize(v2), "min_v1": cp.Minimize(v1)}.get(kind, cp.Maximize(v1))
    if kind == "not_dpp":
        cons[0] = (v0 + v1) * s1 <= s1 * s1  # parameters times parameters
    return cp.Problem(objective, cons), (v0, s1, s2), (v1, v2)


def _bl(kind):
    return lambda **k: _build_lp(**k, kind=kind)


# ---------------------------------------------------------------- the closed form
def _closed_form(v0, s1, s2, T=0.5, a_max=1.0, v_max=6.5, kind="ok"):
    """The lesson's closed form as a learner writes it, with the mistake `kind`."""
    D = {"D_is_a_max": a_max, "D_is_a_max_T": a_max * T}.get(kind, a_max / T)
    S1, S2 = (s1, s2) if kind == "no_T" else (s1 / T, s2 / T)
    first = S1 if kind == "S1_without_v0" else S1 - v0
    half = (S2 + v0) / 2 if kind in ("second_plus_v0", "half_plus_v0") else (S2 - v0) / 2
    third = {"second_plus_v0": (S2 + v0 + D) / 3, "third_plus_v0": (S2 + v0 + D) / 3,
             "third_minus_D": (S2 - v0 - D) / 3}.get(kind, (S2 - v0 + D) / 3)
    terms = {"first": first, "up": v0 + D, "vmax": v_max, "half": half, "third": third}
    terms.pop(kind.removeprefix("no_"), None)
    upper = min(terms.values())
    lower = 0.0 if kind == "no_lower" else max(0.0, v0 - D)
    if kind == "never_infeasible":
        return max(upper, 0.0), True
    if lower > upper + 1e-9:
        return (upper, False) if kind == "upper_when_infeasible" else (0.0, False)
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
    "build_lp": (lambda **k: safety_lp.build_cvxpy(LPParams(**k)), [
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
    s = np.array([safe_distance.safe_distances(wp, (b1, b2)) for wp, b1, b2, _ in lesson09._scenes()])
    assert (s == 0).any() and (s >= 19.9).any() and ((s > 0) & (s < 19.9)).any()


def test_lp_instances_mix_feasible_and_infeasible():
    from interfuser_lite.driving.safety_lp import closed_form_batch

    inst = lesson09._instances()
    _, feasible = closed_form_batch(inst[:, 0], inst[:, 1], inst[:, 2])
    assert 0.2 < feasible.mean() < 0.9


# ---------------------------------------------------------------- safe_distances: each diagnosed mistake
def test_safe_distances_first_blocked_sample():
    _likely(lesson09.check.safe_distances(_sd("first_hit")), "wrong_values", "last FREE sample")


def test_safe_distances_margin_missing():
    _likely(lesson09.check.safe_distances(_sd("no_margin")), "wrong_values", "margin is missing")


def test_safe_distances_margin_not_clipped():
    _likely(lesson09.check.safe_distances(_sd("no_clip")), "wrong_values", "clipped at zero")


def test_safe_distances_t1_t2_swapped():
    _likely(lesson09.check.safe_distances(_sd("swapped")), "wrong_values", "s1 and s2 are swapped")


def test_safe_distances_infinity_on_a_free_path():
    _likely(lesson09.check.safe_distances(_sd("inf")), "wrong_values", "not infinity")


# ---------------------------------------------------------------- build_lp: each diagnosed mistake
def test_build_lp_second_constraint_without_first_step():
    _likely(lesson09.check.build_lp(_bl("no_first_step")), "wrong_values", "lost its first step")


def test_build_lp_first_speed_change_limit_missing():
    _likely(lesson09.check.build_lp(_bl("no_dv1")), "wrong_values", "|v1 - v0| T <= a_max, is missing")


def test_build_lp_first_distance_constraint_missing():
    _likely(lesson09.check.build_lp(_bl("no_dist1")), "wrong_values", "(v0 + v1) T <= s1 is missing")


def test_build_lp_speed_change_without_T():
    _likely(lesson09.check.build_lp(_bl("no_T_in_dv")), "wrong_values", "a bound in metres")


def test_build_lp_halved_distances():
    _likely(lesson09.check.build_lp(_bl("halved")), "wrong_values", "trapezoid")


def test_build_lp_v2_unbounded():
    _likely(lesson09.check.build_lp(_bl("no_v2_bounds")), "wrong_values", "v2 has no bounds")


def test_build_lp_maximises_v2():
    _likely(lesson09.check.build_lp(_bl("max_v2")), "wrong_values", "maximises v1 only")


def test_build_lp_minimises():
    _likely(lesson09.check.build_lp(_bl("min_v1")), "wrong_values", "cp.Minimize")


def test_build_lp_not_dpp():
    _likely(lesson09.check.build_lp(_bl("not_dpp")), "wrong_values", "multiplied by another parameter")


# ---------------------------------------------------------------- closed_form: each diagnosed mistake
def test_closed_form_distances_not_divided_by_T():
    r = lesson09.check.closed_form(_cf("no_T"))
    _likely(r, "wrong_values", "not divided by T")
    assert "[m/s]" in r.message and "[m]" in r.message        # the lesson of "What the units say"


def test_closed_form_D_is_a_max_times_T():
    _likely(lesson09.check.closed_form(_cf("D_is_a_max_T")), "wrong_values", "D = a_max * T")


def test_closed_form_D_is_a_max():
    _likely(lesson09.check.closed_form(_cf("D_is_a_max")), "wrong_values", "D = a_max:")


def test_closed_form_sign_error_in_the_second_constraint():
    for kind in ("second_plus_v0", "half_plus_v0", "third_minus_D"):
        _likely(lesson09.check.closed_form(_cf(kind)), "wrong_values", "sign error in the second distance constraint")


def test_closed_form_never_infeasible():
    _likely(lesson09.check.closed_form(_cf("never_infeasible")), "wrong_values", "never says infeasible")
    always = lambda *a, **k: (0.3, True)   # noqa: E731 - a learner's one-liner
    _likely(lesson09.check.closed_form(always), "wrong_values", "never says infeasible")


def test_closed_form_lower_bound_missing():
    _likely(lesson09.check.closed_form(_cf("no_lower")), "wrong_values", "lower bound max(0, v0 - D)")


def test_closed_form_third_term_missing():
    _likely(lesson09.check.closed_form(_cf("no_third")), "wrong_values", "(S2 - v0 + D) / 3 term is missing")
    # (S2 + v0 + D) / 3 is never the smallest term: the same answers as without it
    _likely(lesson09.check.closed_form(_cf("third_plus_v0")), "wrong_values", "with + v0 it never is")


def test_closed_form_half_term_missing():
    _likely(lesson09.check.closed_form(_cf("no_half")), "wrong_values", "(S2 - v0) / 2 term is missing")


def test_closed_form_first_constraint_without_v0():
    _likely(lesson09.check.closed_form(_cf("S1_without_v0")), "wrong_values", "covers part of s1")


def test_closed_form_speed_rise_limit_missing():
    _likely(lesson09.check.closed_form(_cf("no_up")), "wrong_values", "v0 + D [m/s] is missing")


def test_closed_form_speed_limit_missing():
    _likely(lesson09.check.closed_form(_cf("no_vmax")), "wrong_values", "v_max [m/s] is missing")


def test_closed_form_infeasible_does_not_brake():
    _likely(lesson09.check.closed_form(_cf("upper_when_infeasible")), "wrong_values", "must give v1 = 0")
