"""Checks for lesson 09, the safety controller (reference: `interfuser_lite.driving.safe_distance`,
`interfuser_lite.driving.safety_lp`).

    from interfuser_lite.checks.lesson09 import check, hint, solution
    check.safe_distances(safe_distances)
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from interfuser_lite.checks._core import (
    CheckFailure,
    Diagnosis,
    Lesson,
    _diagnose,
    call,
    expect,
    expect_array,
    expect_type,
)
from interfuser_lite.driving import safe_distance, safety_lp
from interfuser_lite.driving.safety_lp import LPParams

lesson = Lesson(9)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

EGO_L, EGO_W = safe_distance.EGO_LENGTH_M, safe_distance.EGO_WIDTH_M


# ---------------------------------------------------------------- small scenes
def _path(kind: str) -> np.ndarray:
    """(10, 2) ego-frame waypoints 2 m apart: straight, or turning left / right."""
    if kind == "straight":
        return np.stack([2.0 * np.arange(1, 11), np.zeros(10)], axis=1)
    sign = 1.0 if kind == "left" else -1.0
    r = 12.0                                    # [m] turn radius
    theta = 2.0 * np.arange(1, 11) / r          # arc length 2 m per waypoint
    return np.stack([r * np.sin(theta), sign * r * (1 - np.cos(theta))], axis=1)


def _boxes(rng: np.random.Generator, n: int, near: np.ndarray) -> np.ndarray:
    """n boxes [x, y, yaw, length, width] scattered around points of the path."""
    if n == 0:
        return np.zeros((0, 5))
    centres = near[rng.integers(0, len(near), n)] + rng.normal(0.0, 1.8, (n, 2))
    sizes = np.where(rng.random((n, 1)) < 0.5, [[1.6, 1.6]], [[4.4, 1.9]])  # doubled pedestrians / cars
    return np.column_stack([centres, rng.uniform(-np.pi, np.pi, n), sizes])


def _scenes() -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """(waypoints, boxes_t1, boxes_t2, s_bar): blocked, free, already overlapping, empty sets."""
    rng = np.random.default_rng(9)
    scenes = []
    for i in range(14):
        wp = _path(("straight", "left", "right")[i % 3])
        b1 = _boxes(rng, int(rng.integers(0, 3)), wp[2:])
        b2 = b1.copy()
        if len(b2):
            b2[:, :2] += rng.normal(0.0, 1.5, (len(b2), 2))   # the objects moved by t2
        b2 = np.concatenate([b2, _boxes(rng, int(rng.integers(0, 2)), wp[1:])])
        scenes.append((wp, b1, b2, (2.0, 1.0, 3.0)[i % 3]))
    wp = _path("straight")
    # t2 closer
    scenes.append((wp, np.array([[9.0, 0.3, 0.0, 1.6, 1.6]]), np.array([[5.0, 0.0, 0.3, 4.4, 1.9]]), 2.0))
    # overlaps now
    scenes.append((wp, np.array([[1.0, 0.5, 0.0, 1.6, 1.6]]), np.array([[1.0, 0.5, 0.0, 1.6, 1.6]]), 2.0))
    # nothing on the path
    scenes.append((wp, np.array([[8.0, 6.0, 0.0, 4.4, 1.9]]), np.zeros((0, 5)), 2.0))
    # s' < s_bar
    scenes.append((wp, np.array([[3.8, 0.0, 0.0, 1.6, 1.6]]), np.array([[3.4, 0.0, 0.0, 1.6, 1.6]]), 2.0))
    return scenes


def _free(wp: np.ndarray, boxes: np.ndarray, *, first_hit: bool = False, no_path_end: bool = False) -> float:
    """free_distance, or a known mistake of it (for diagnoses only)."""
    arc, xy, yaw = safe_distance.sample_path(wp)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    if len(boxes) == 0:
        return np.inf if no_path_end else float(arc[-1])
    ego = np.column_stack([xy, yaw, np.full_like(yaw, EGO_L), np.full_like(yaw, EGO_W)])
    blocked = safe_distance.boxes_overlap(ego, boxes).any(axis=1)
    if not blocked.any():
        return np.inf if no_path_end else float(arc[-1])
    first = int(np.argmax(blocked))
    if first_hit:
        return float(arc[first])
    return 0.0 if first == 0 else float(arc[first - 1])


# ---------------------------------------------------------------- task 1
@lesson.exercise(
    "safe_distances", task=1,
    hints=[
        "For each time (boxes_t1, then boxes_t2): sample the path with sample_path(waypoints), build one ego box "
        "[x, y, yaw, ego_length, ego_width] per sample, and ask boxes_overlap(ego_boxes, boxes) which samples hit "
        "any box (.any(axis=1)).",
        "s' is the arc length of the LAST FREE sample before the first blocked one: arc[first - 1] (0 when the "
        "very first sample is blocked, arc[-1] when nothing blocks). np.argmax(blocked) finds the first True.",
        "Then the margin: s = max(s' - s_bar, 0) for each of the two. Return (s1, s2) as two floats.",
    ],
    success="These two numbers are all the LP will know of the world: how far the car may go along its own path "
            "before it touches an object where the tracker expects it at 0.5 s and at 1 s, minus a margin.",
    reference=safe_distance.safe_distances,
)
def _check_safe_distances(fn):
    scenes = _scenes()
    got, want, variants = [], [], {k: [] for k in ("first_hit", "no_margin", "no_clip", "swapped", "inf")}
    for i, (wp, b1, b2, s_bar) in enumerate(scenes):
        what = f"safe_distances(waypoints, boxes_t1, boxes_t2, s_bar={s_bar}) on scene {i}"
        out = call(fn, wp, b1, b2, s_bar=s_bar, what=what)
        if isinstance(out, np.ndarray):
            out = tuple(out.tolist())
        expect_type(out, (tuple, list), what, "Return the pair (s1, s2).")
        expect(len(out) == 2, "wrong_shape", f"{what} should return two numbers (s1, s2), got {len(out)}.")
        try:
            got.append([float(out[0]), float(out[1])])
        except (TypeError, ValueError):
            raise CheckFailure("wrong_type", f"{what} should return two numbers, got {out!r}.") from None
        sp = safe_distance.safe_distances(wp, (b1, b2))
        want.append(safe_distance.apply_margin(np.array(sp), s_bar).tolist())
        fh = np.array([_free(wp, b1, first_hit=True), _free(wp, b2, first_hit=True)])
        variants["first_hit"].append(np.maximum(fh - s_bar, 0.0))
        variants["no_margin"].append(np.array(sp))
        variants["no_clip"].append(np.array(sp) - s_bar)
        variants["swapped"].append(safe_distance.apply_margin(np.array(sp[::-1]), s_bar))
        inf = np.array([_free(wp, b1, no_path_end=True), _free(wp, b2, no_path_end=True)])
        variants["inf"].append(np.maximum(inf - s_bar, 0.0))
    got, want = np.array(got), np.array(want)
    v = {k: np.array(a) for k, a in variants.items()}
    diagnoses = [
        Diagnosis("your distances are one sample (0.25 m) too long: s' is the arc length of the last FREE sample, "
                  "arc[first - 1], not of the first blocked one.", variant=v["first_hit"]),
        Diagnosis("the margin is missing: return s = max(s' - s_bar, 0), not s'.", variant=v["no_margin"]),
        Diagnosis("some distances are negative: the margin is clipped at zero, s = max(s' - s_bar, 0).",
                  predicate=lambda g: np.nanmin(g) < -1e-9),
        Diagnosis("s1 and s2 are swapped: s1 uses the boxes forecast for t1 = 0.5 s, s2 those for 1 s.",
                  variant=v["swapped"]),
        Diagnosis("when nothing blocks the path, s' is the whole path length arc[-1] (the car has no waypoints "
                  "beyond it), not infinity.", predicate=lambda g: np.isinf(g).any()),
    ]
    expect_array(got, want, "the (s1, s2) of the scenes", atol=1e-6, axes=("scene", "s1/s2 column"),
                 diagnoses=diagnoses)


# ---------------------------------------------------------------- instances of the LP
def _instances(n: int = 60, seed: int = 9) -> np.ndarray:
    """(n + 3, 3) [v0, s1, s2]: a mix of feasible and infeasible instances, with zeros (blocked), and three
    where an object forecast for 1 s is nearer than the one for 0.5 s (s2 < s1) and the car is slow, so that
    v2 >= 0 is what limits v1 (a programme without v2's bounds differs only there)."""
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(0.0, 8.0, n)
    s1 = rng.uniform(0.0, 12.0, n) * (rng.random(n) > 0.1)
    s2 = s1 + rng.uniform(0.0, 14.0, n) * (rng.random(n) > 0.1)
    v0[:4] = 0.0
    crossing = np.array([[0.0, 10.0, 1.0], [0.5, 6.0, 1.5], [1.0, 8.0, 2.5]])
    return np.concatenate([np.column_stack([v0, s1, s2]), crossing])


PARAM_SETS = (LPParams(), LPParams(a_max=0.6, v_max=5.0))


def _where(inst: np.ndarray, i: int) -> str:
    """Instance i said with its units."""
    v0, s1, s2 = inst[i]
    return f"v0 = {v0:.2f} m/s, s1 = {s1:.2f} m, s2 = {s2:.2f} m"


def _same_answers(got_v1: np.ndarray, got_feasible: np.ndarray, v1: np.ndarray, feasible: np.ndarray,
                  atol: float) -> bool:
    """Whether an answer is a variant's: the same feasibility everywhere and the same v1 where feasible."""
    return bool(np.array_equal(got_feasible, feasible)
                and np.allclose(got_v1[feasible], v1[feasible], atol=atol, rtol=0))


def _mistakes(got_feasible: np.ndarray, variants: dict[str, Callable[[], tuple]], messages: dict[str, str],
              atol: float) -> list[Diagnosis]:
    """One Diagnosis per known mistake: the learner's v1 (and got_feasible) are that variant's answers.
    variants: kind -> a function giving the variant's (v1, feasible), called only when a diagnosis is sought."""
    return [Diagnosis(messages[k], predicate=lambda g, f=f: _same_answers(np.asarray(g, float), got_feasible, *f(),
                                                                          atol=atol))
            for k, f in variants.items()]


def _linprog_v1(v0, s1, s2, p: LPParams, kind: str = "ok") -> tuple[float, bool]:
    """v1 of the paper LP (variables [v1, v2]), or of a known mistake of it, by scipy's HiGHS: for diagnoses only."""
    from scipy.optimize import linprog

    T = p.T
    D = p.a_max if kind == "D_is_a_max" else p.a_max / T
    c = 0.5 if kind == "halved" else 1.0                                      # the distances' factor
    rows = []  # (coefficients of [v1, v2], bound): one row of A_ub and of b_ub each
    if kind != "drop_dist1":
        rows.append(([c * T, 0.0], s1 - c * v0 * T))                          # (v0 + v1) T <= s1
    if kind == "drop_first":
        rows.append(([T, T], s2))                                             # (v1 + v2) T <= s2
    else:
        rows.append(([2 * c * T, c * T], s2 - c * v0 * T))                    # (v0 + 2 v1 + v2) T <= s2
    if kind != "drop_dv1":
        rows += [([1.0, 0.0], v0 + D), ([-1.0, 0.0], D - v0)]                 # |v1 - v0| <= D
    rows += [([-1.0, 1.0], D), ([1.0, -1.0], D)]                              # |v2 - v1| <= D
    A, b = zip(*rows)
    v2_bounds = (None, None) if kind == "no_v2_bounds" else (0, p.v_max)
    res = linprog([-1.0, 0.0], A_ub=np.array(A), b_ub=np.array(b), bounds=[(0, p.v_max), v2_bounds],
                  method="highs")
    return (float(res.x[0]), True) if res.status == 0 else (0.0, False)


def _reference_v1(inst: np.ndarray, p: LPParams) -> tuple[np.ndarray, np.ndarray]:
    v1, feasible = safety_lp.closed_form_batch(inst[:, 0], inst[:, 1], inst[:, 2], p)
    return v1, feasible


# ---------------------------------------------------------------- task 2
LP_MISTAKES = {  # kind -> what the learner's programme got wrong (for _linprog_v1's variants)
    "drop_first": "the second distance constraint has lost its first step: the car covers (v0 + v1) T in the "
                  "first step and (v1 + v2) T in the second, and both count against s2.",
    "drop_dv1": "the speed-change limit of the first step, |v1 - v0| T <= a_max, is missing: without it the car "
                "may jump from v0 to any speed (or stop) in 0.5 s.",
    "drop_dist1": "the first distance constraint (v0 + v1) T <= s1 is missing.",
    "D_is_a_max": "the speed-change constraints lost their T: the appendix writes |v1 - v0| T <= a_max, a bound in "
                  "metres, so the speed may change by a_max / T per step, not by a_max.",
    "halved": "your distance constraints are halved, (v0 + v1) T / 2 <= s1: that is the trapezoid of the section "
              "'What the units say' below; the appendix's programme (the one to build here) writes (v0 + v1) T <= s1.",
    "no_v2_bounds": "v2 has no bounds: 0 <= v2 <= v_max holds for the second step too (a negative v2 would let "
                    "the car 'reverse' its way into s2).",
}


@lesson.exercise(
    "build_lp", task=2,
    hints=[
        "v0, s1, s2 = cp.Parameter(), cp.Parameter(), cp.Parameter(); v1, v2 = cp.Variable(), cp.Variable(). "
        "T, a_max and v_max are plain Python numbers (they are fixed when the problem is built).",
        "Write the six lines of the appendix as a list: (v0 + v1) * T <= s1, (v0 + v1) * T + (v1 + v2) * T <= s2, "
        "cp.abs(v1 - v0) * T <= a_max, cp.abs(v2 - v1) * T <= a_max, and the bounds 0 <= v1, v1 <= v_max, "
        "0 <= v2, v2 <= v_max.",
        "problem = cp.Problem(cp.Maximize(v1), constraints); return problem, (v0, s1, s2), (v1, v2). "
        "problem.is_dpp() must be True: parameters are only added or multiplied by constants.",
    ],
    success="The appendix's programme, line for line, canonicalised once: each control step only fills in "
            "v0, s1, s2 and solves. It agrees with the library on feasible and infeasible instances.",
    reference=safety_lp.build_cvxpy,
)
def _check_build_lp(fn):
    import cvxpy as cp

    for p in PARAM_SETS:
        what = f"build_lp(T={p.T}, a_max={p.a_max}, v_max={p.v_max})"
        out = call(fn, T=p.T, a_max=p.a_max, v_max=p.v_max, what=what)
        expect_type(out, tuple, what, "Return (problem, (v0, s1, s2), (v1, v2)).")
        expect(len(out) == 3, "wrong_shape", f"{what} should return three things: problem, (v0, s1, s2), (v1, v2); "
                                             f"got {len(out)}.")
        problem, params, variables = out
        expect_type(problem, cp.Problem, f"the first thing {what} returns", "Build it with cp.Problem(...).")
        expect(len(params) == 3 and all(isinstance(q, cp.Parameter) for q in params), "wrong_type",
               f"{what}: the second item should be the three cp.Parameter objects (v0, s1, s2), so that each "
               f"control step only fills in numbers.")
        expect(len(variables) == 2 and all(isinstance(q, cp.Variable) for q in variables), "wrong_type",
               f"{what}: the third item should be the two cp.Variable objects (v1, v2).")
        expect(problem.is_dpp(), "wrong_values",
               f"{what} is not DPP (problem.is_dpp() is False), so cvxpy would canonicalise it again at every "
               f"solve.\nLikely mistake: a parameter multiplied by another parameter or by a variable; multiply "
               f"parameters only by constants (T, a_max).")
        v1_var, v2_var = variables
        objective_vars = {id(x) for x in problem.objective.expr.variables()}
        if not isinstance(problem.objective, cp.Maximize):
            raise CheckFailure("wrong_values", f"{what} minimises its objective.\nLikely mistake: cp.Minimize; the "
                                               f"paper maximises the desired speed v1 (cp.Maximize(v1)).")
        if objective_vars != {id(v1_var)}:
            raise CheckFailure("wrong_values", f"{what} maximises something other than v1.\nLikely mistake: "
                                               f"maximising v2, or v1 + v2; the paper maximises v1 only and leaves "
                                               f"v2 free - it only has to exist.")
        inst = _instances()
        want_v1, want_feasible = _reference_v1(inst, p)
        got_v1, got_feasible = np.zeros(len(inst)), np.zeros(len(inst), bool)
        for i, (v0, s1, s2) in enumerate(inst):
            params[0].value, params[1].value, params[2].value = v0, s1, s2
            try:
                problem.solve(solver="CLARABEL")
            except cp.error.SolverError as err:
                raise CheckFailure("crashed", f"{what}: the solver failed on {_where(inst, i)}: {err}") from None
            if problem.status in ("optimal", "optimal_inaccurate"):
                got_v1[i], got_feasible[i] = float(v1_var.value), True
            elif problem.status not in ("infeasible", "infeasible_inaccurate"):
                raise CheckFailure("wrong_values", f"{what}: status {problem.status!r} on {_where(inst, i)}; every "
                                                   f"instance is either optimal or infeasible.")
        got_v1 = np.where(got_feasible, got_v1, 0.0)
        variants = {k: (lambda k=k: tuple(np.array(a) for a in zip(*(_linprog_v1(*row, p, k) for row in inst))))
                    for k in LP_MISTAKES}       # 60 linprogs each, solved only for a wrong answer
        diagnoses = _mistakes(got_feasible, variants, LP_MISTAKES, atol=1e-4)
        if not np.array_equal(got_feasible, want_feasible):
            bad, n_bad = int(np.argmax(got_feasible != want_feasible)), int((got_feasible != want_feasible).sum())
            raise CheckFailure("wrong_values", f"{what}: feasibility differs on {n_bad} of {len(inst)} instances, "
                                               f"first at {_where(inst, bad)} (yours: "
                                               f"{'feasible' if got_feasible[bad] else 'infeasible'})."
                                               + _diagnose(got_v1, diagnoses))
        expect_array(got_v1, want_v1, f"v1 [m/s] of {what} over {len(inst)} instances (v0, s1, s2)", atol=1e-5,
                     axes=("instance",), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 3
CLOSED_FORM_MISTAKES = {  # kind -> what a closed form with that mistake got wrong, said in units
    "no_T": "your distances are not divided by T: S1 - v0 then subtracts a speed [m/s] from a distance [m]. "
            "Divide first: S1 = s1 / T and S2 = s2 / T [m / s] are the distances in units of speed.",
    "D_is_a_max_T": "D = a_max * T: in the paper's form |v1 - v0| T <= a_max bounds a distance [m], so the "
                    "largest speed change per step is D = a_max / T [m/s] (2 m/s with T = 0.5 s, a_max = 1), not "
                    "a_max * T (that is the consistent form's D, for an a_max in m/s^2).",
    "D_is_a_max": "D = a_max: a_max is not a speed change. In the paper's form |v1 - v0| T <= a_max is in metres, "
                  "so the speed may change by D = a_max / T [m/s] per step.",
    "second_plus_v0": "a sign error in the second distance constraint: (v0 + 2 v1 + v2) T <= s2 moves v0 [m/s] to "
                      "the right-hand side with a minus - v1 <= (S2 - v0) / 2 and v1 <= (S2 - v0 + D) / 3.",
    "half_plus_v0": "a sign error in the second distance constraint: with v2 >= 0, v0 + 2 v1 + v2 <= S2 gives "
                    "v1 <= (S2 - v0) / 2 - the current speed v0 [m/s] is subtracted from S2, not added.",
    "third_minus_D": "a sign error in the second distance constraint: the slowest second step is v2 = v1 - D, so "
                     "v0 + 2 v1 + (v1 - D) <= S2 gives v1 <= (S2 - v0 + D) / 3 - D [m/s] enters with a plus.",
    "never_infeasible": "your closed form never says infeasible: when even slowing down as fast as allowed, to "
                        "v0 - D [m/s], is above the upper bound, no speed keeps the car within s1 and s2 [m] - "
                        "return (0.0, False) when lower > upper, with lower = max(0, v0 - D).",
    "no_lower": "the lower bound max(0, v0 - D) [m/s] is missing from the feasibility test: a car too fast to slow "
                "down within s1, s2 has no feasible v1 at all (brake).",
    "no_third": "the (S2 - v0 + D) / 3 term is missing, or never the smallest (with + v0 it never is): it is "
                "what keeps some v2 within D of v1 while the two steps fit in s2; v0 [m/s] enters with a minus.",
    "no_half": "the (S2 - v0) / 2 term is missing: with v2 >= 0, the two steps (v0 + 2 v1 + v2) T fit in s2 only "
               "if v1 <= (S2 - v0) / 2.",
    "S1_without_v0": "the first distance constraint (v0 + v1) T <= s1 gives v1 <= S1 - v0: the current speed v0 "
                     "[m/s] covers part of s1 too.",
    "no_up": "the term v0 + D [m/s] is missing: the speed may rise by at most D per step.",
    "no_vmax": "the term v_max [m/s] is missing: v1 may not exceed the speed limit.",
}


def _closed_variant(inst: np.ndarray, p: LPParams, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """The closed form with one known mistake (for diagnoses only): (v1, feasible), v1 = 0 where infeasible."""
    v0, s1, s2 = inst[:, 0], inst[:, 1], inst[:, 2]
    D = {"D_is_a_max": p.a_max, "D_is_a_max_T": p.a_max * p.T}.get(kind, p.a_max / p.T)
    S1, S2 = (s1, s2) if kind == "no_T" else (s1 / p.T, s2 / p.T)
    sign = {"second_plus_v0": (1, 1), "half_plus_v0": (1, -1)}.get(kind, (-1, -1))
    terms = {"S1": S1 if kind == "S1_without_v0" else S1 - v0, "up": v0 + D, "vmax": np.full_like(v0, p.v_max),
             "half": 0.5 * (S2 + sign[0] * v0),
             "third": (S2 + sign[1] * v0 + (-D if kind == "third_minus_D" else D)) / 3.0}
    for drop in ("third", "half", "up", "vmax"):
        if kind == f"no_{drop}":
            del terms[drop]
    upper = np.minimum.reduce(list(terms.values()))
    lower = np.zeros_like(v0) if kind == "no_lower" else np.maximum(0.0, v0 - D)
    feasible = np.ones(len(v0), bool) if kind == "never_infeasible" else lower <= upper + 1e-9
    return np.where(feasible, np.maximum(upper, lower), 0.0), feasible


@lesson.exercise(
    "closed_form", task=3,
    hints=[
        "In units of speed: S1 = s1 / T, S2 = s2 / T and D = a_max / T (the largest speed change per step). "
        "v1 is feasible when lower <= v1 <= upper.",
        "lower = max(0, v0 - D); upper = min(S1 - v0, v0 + D, v_max, (S2 - v0) / 2, (S2 - v0 + D) / 3). The last "
        "two come from asking that SOME v2 exists for this v1.",
        "If lower > upper (allow 1e-9 of round-off) return (0.0, False): brake. Otherwise return (upper, True).",
    ],
    success="Five comparisons replace an interior-point solver and give the same v1 on every instance - cheap "
            "enough to run at every 20 Hz control step.",
    reference=safety_lp.desired_speed,
)
def _check_closed_form(fn):
    inst = _instances(400, seed=90)
    for p in PARAM_SETS:
        what = f"closed_form(v0, s1, s2, T={p.T}, a_max={p.a_max}, v_max={p.v_max})"
        got_v1, got_feasible = np.zeros(len(inst)), np.zeros(len(inst), bool)
        for i, (v0, s1, s2) in enumerate(inst):
            out = call(fn, float(v0), float(s1), float(s2), T=p.T, a_max=p.a_max, v_max=p.v_max, what=what)
            expect_type(out, (tuple, list), what, "Return the pair (v1, feasible).")
            expect(len(out) == 2, "wrong_shape", f"{what} should return (v1, feasible), got {len(out)} items.")
            got_v1[i], got_feasible[i] = float(out[0]), bool(out[1])
        want_v1, want_feasible = _reference_v1(inst, p)
        variants = {k: (lambda k=k: _closed_variant(inst, p, k)) for k in CLOSED_FORM_MISTAKES}
        diagnoses = _mistakes(got_feasible, variants, CLOSED_FORM_MISTAKES, atol=1e-9)
        if not np.array_equal(got_feasible, want_feasible):
            bad, n_bad = int(np.argmax(got_feasible != want_feasible)), int((got_feasible != want_feasible).sum())
            mistake = _diagnose(got_v1, diagnoses)
            if not mistake and got_feasible.all():    # never infeasible, whatever its v1
                mistake = f"\nLikely mistake: {CLOSED_FORM_MISTAKES['never_infeasible']}"
            raise CheckFailure("wrong_values", f"{what}: feasible differs on {n_bad} of {len(inst)} instances, first "
                                               f"at {_where(inst, bad)} (yours: {bool(got_feasible[bad])}).{mistake}")
        diagnoses.append(Diagnosis("an infeasible instance must give v1 = 0 m/s (the car brakes).",
                                   predicate=lambda g: np.any(np.abs(g[~want_feasible]) > 1e-9)))
        expect_array(got_v1, want_v1, f"v1 [m/s] of {what} over {len(inst)} instances",
                     atol=1e-9, axes=("instance",), diagnoses=diagnoses)
