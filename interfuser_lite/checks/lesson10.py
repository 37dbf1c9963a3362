"""Checks for lesson 10, driving in closed loop (reference: `interfuser_lite.world.metrics`).

    from interfuser_lite.checks.lesson10 import check, hint, solution
    check.route_scores(route_scores)
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.checks._core import CheckFailure, Diagnosis, Lesson, call, expect, expect_array, expect_type
from interfuser_lite.world import metrics
from interfuser_lite.world.infractions import (
    AGENT_BLOCKED,
    COLLISION_PEDESTRIAN,
    COLLISION_STATIC,
    COLLISION_VEHICLE,
    PENALTY,
    RED_LIGHT,
    ROUTE_TIMEOUT,
    STOP_SIGN,
)

lesson = Lesson(10)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

KINDS = [COLLISION_PEDESTRIAN, COLLISION_VEHICLE, COLLISION_STATIC, RED_LIGHT, STOP_SIGN, AGENT_BLOCKED]
SUMMARY_KEYS = ("DS", "RC", "IS", "collision_static_per_km", "collision_pedestrian_per_km",
                "collision_vehicle_per_km", "red_light_per_km", "agent_blocked_per_km")


def _routes(seed: int, n: int) -> list[dict]:
    """n seeded route outcomes: events, completed and outside distances [m], route length [m]."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        length = float(rng.uniform(250.0, 600.0))
        completed = length if rng.random() < 0.5 else float(rng.uniform(0.2, 1.0) * length)
        if i == 0:
            completed = length * 1.004          # the completion tolerance can overshoot: RC is clipped at 100
        k = int(rng.integers(0, 4))
        events = [str(e) for e in rng.choice(KINDS, size=k)]
        if i == 1:
            events = [COLLISION_VEHICLE, COLLISION_VEHICLE, RED_LIGHT]   # repeated penalties multiply
        if i == 2:
            events = [ROUTE_TIMEOUT]                                       # ends the route, no penalty
        outside = 0.0 if rng.random() < 0.4 else float(rng.uniform(0.0, 0.15) * length)
        out.append({"events": events, "completed_m": completed, "route_length_m": length, "outside_m": outside})
    return out


# ---------------------------------------------------------------- task 1
def _scores_variant(r: dict, kind: str) -> np.ndarray:
    """(RC, IS, DS) as a known mistake computes them (for diagnoses only)."""
    rc = 100.0 * min(max(r["completed_m"] / r["route_length_m"], 0.0), 1.0)
    pens = [PENALTY.get(e, 0.0 if kind == "zero_default" else 1.0) for e in r["events"]]
    outside = 1.0 - min(r["outside_m"] / r["route_length_m"], 1.0)
    if kind == "percent_not_scaled":
        outside = 1.0 - 100.0 * min(r["outside_m"] / r["route_length_m"], 1.0)
    is_ = float(np.prod(pens)) * outside
    if kind in ("added", "added_clipped"):
        is_ = 1.0 - sum(1.0 - p for p in pens)
        is_ = (max(is_, 0.0) if kind == "added_clipped" else is_) * outside
    elif kind == "no_outside":
        is_ = float(np.prod(pens))
    elif kind == "unique":
        is_ = float(np.prod([PENALTY.get(e, 1.0) for e in set(r["events"])])) * outside
    elif kind == "no_clip":
        rc = 100.0 * r["completed_m"] / r["route_length_m"]
    elif kind == "fraction":
        rc = rc / 100.0
    return np.array([rc, is_, rc * is_])


@lesson.exercise(
    "route_scores", task=1,
    hints=[
        "RC = 100 * completed_m / route_length_m, clipped to [0, 100].",
        "IS starts at 1.0 and is MULTIPLIED by the penalty of every event (PENALTY.get(kind, 1.0): route-ending "
        "events have none), twice for two collisions; then by (1 - outside_pct / 100) with "
        "outside_pct = 100 * outside_m / route_length_m (clipped to [0, 100]).",
        "DS = RC * IS. Return {'RC': ..., 'IS': ..., 'DS': ...}.",
    ],
    success="That is the leaderboard's score of one route: progress times a product of discounts, so two "
            "collisions cost more than one, and a route driven half on the wrong side loses half its score.",
    reference=metrics.route_scores,
)
def _check_route_scores(fn):
    routes = _routes(10, 24)
    got, want = [], []
    for i, r in enumerate(routes):
        what = (f"route_scores({r['events']}, completed_m={r['completed_m']:.1f}, "
                f"route_length_m={r['route_length_m']:.1f}, outside_m={r['outside_m']:.1f})")
        out = call(fn, list(r["events"]), r["completed_m"], r["route_length_m"], r["outside_m"], what=what)
        expect_type(out, dict, what, "Return a dict {'RC': ..., 'IS': ..., 'DS': ...}.")
        missing = [k for k in ("RC", "IS", "DS") if k not in out]
        expect(not missing, "wrong_values", f"{what} has no key(s) {', '.join(missing)}.")
        got.append([float(out["RC"]), float(out["IS"]), float(out["DS"])])
        ref = metrics.route_scores(r["events"], r["completed_m"], r["route_length_m"], r["outside_m"])
        want.append([ref["RC"], ref["IS"], ref["DS"]])
    got, want = np.array(got), np.array(want)
    variants = {k: np.array([_scores_variant(r, k) for r in routes])
                for k in ("added", "added_clipped", "no_outside", "unique", "no_clip", "fraction", "zero_default",
                          "percent_not_scaled")}
    diagnoses = [
        Diagnosis("penalties are multiplied, not added: IS = 0.6 x 0.6 x 0.7 for two vehicle collisions and a "
                  "red light, not 1 - 0.4 - 0.4 - 0.3.", variant=variants["added"]),
        Diagnosis("penalties are multiplied, not added: IS = 0.6 x 0.6 x 0.7 for two vehicle collisions and a "
                  "red light, not 1 - 0.4 - 0.4 - 0.3.", variant=variants["added_clipped"]),
        Diagnosis("the outside-lane factor is missing: IS is also multiplied by (1 - outside_pct / 100).",
                  variant=variants["no_outside"]),
        Diagnosis("every event counts, even the same kind twice: two vehicle collisions cost 0.6 x 0.6.",
                  variant=variants["unique"]),
        Diagnosis("RC is clipped to [0, 100]: a route counted as completed within the tolerance must not "
                  "exceed 100.", variant=variants["no_clip"]),
        Diagnosis("RC is a percentage, 100 x completed / length (in [0, 100]).", variant=variants["fraction"]),
        Diagnosis("an event without a penalty (a route-ending one: blocked, deviation, timeout) zeroes your IS: "
                  "it has no penalty, so it multiplies IS by PENALTY.get(kind, 1.0) - the default is 1, not 0.",
                  variant=variants["zero_default"]),
        Diagnosis("the outside-lane factor mixes a percentage with a fraction: outside_pct is in [0, 100], so the "
                  "factor is 1 - outside_pct / 100 (some of your IS are negative).",
                  variant=variants["percent_not_scaled"]),
    ]
    expect_array(got, want, "(RC, IS, DS) of the routes", atol=1e-6, axes=("route", "RC/IS/DS column"),
                 diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
def _results(seed: int, n: int, route_seed: int = 0) -> list[dict]:
    """n per-route metric dicts as World.metrics() writes them (one seed)."""
    rng = np.random.default_rng(seed)
    out = []
    for i, r in enumerate(_routes(seed, n)):
        if i == 0:
            r["events"] = [COLLISION_VEHICLE, AGENT_BLOCKED]
            r["completed_m"] = 0.3 * r["route_length_m"]      # a short drive with infractions: per km is not per route
        scores = metrics.route_scores(r["events"], r["completed_m"], r["route_length_m"], r["outside_m"])
        out.append({"route": f"short-{i:02d}", "seed": route_seed, **scores, "completed_m": r["completed_m"],
                    "route_length_m": r["route_length_m"],
                    "events": [{"kind": k, "t_s": float(rng.uniform(0, 100))} for k in r["events"]]})
    return out


def _summary_variant(results: list[dict], kind: str) -> np.ndarray:
    ref = metrics.aggregate(results)["per_seed"][results[0]["seed"]]
    row = np.array([ref[k] for k in SUMMARY_KEYS])
    if kind == "ds_product":
        row[0] = np.mean([r["RC"] for r in results]) * np.mean([r["IS"] for r in results])
    elif kind == "per_route_rate":
        for j, key in enumerate(SUMMARY_KEYS[3:], start=3):
            kind_name = key[: -len("_per_km")]
            row[j] = np.mean([sum(e["kind"] == kind_name for e in r["events"]) / (r["completed_m"] / 1000.0)
                              for r in results])
    elif kind in ("route_km", "per_m", "counts"):
        km = {"route_km": sum(r["route_length_m"] for r in results) / 1000.0,
              "per_m": sum(r["completed_m"] for r in results), "counts": 1.0}[kind]
        for j, key in enumerate(SUMMARY_KEYS[3:], start=3):
            kind_name = key[: -len("_per_km")]
            row[j] = sum(e["kind"] == kind_name for r in results for e in r["events"]) / km
    return row


@lesson.exercise(
    "summarize_routes", task=2,
    hints=[
        "DS, RC and IS: each is the plain mean of the per-route values, np.mean([r['DS'] for r in results]).",
        "Infractions per km: count the events of that kind over ALL routes, and divide by the km actually driven, "
        "sum(r['completed_m']) / 1000 - one ratio over the whole set, not a mean of per-route ratios.",
        "The keys are 'DS', 'RC', 'IS' and f'{kind}_per_km' for kind in collision_static, collision_pedestrian, "
        "collision_vehicle, red_light, agent_blocked.",
    ],
    success="Each score is averaged over routes on its own, so mean DS is not mean RC x mean IS: a route "
            "with a good RC and a bad IS pulls them apart. Infractions per km weigh each route by its distance.",
    reference=metrics.aggregate,
)
def _check_summarize_routes(fn):
    for seed, n in ((11, 10), (12, 6)):
        results = _results(seed, n)
        what = f"summarize_routes(results) on {n} routes"
        out = call(fn, [dict(r, events=[dict(e) for e in r["events"]]) for r in results], what=what)
        expect_type(out, dict, what, "Return a dict with keys DS, RC, IS and the <kind>_per_km rates.")
        missing = [k for k in SUMMARY_KEYS if k not in out]
        expect(not missing, "wrong_values", f"{what} has no key(s) {', '.join(missing)}.")
        try:
            got = np.array([float(out[k]) for k in SUMMARY_KEYS])
        except (TypeError, ValueError):
            raise CheckFailure("wrong_type", f"{what}: every value should be one number.") from None
        ref = metrics.aggregate(results)["per_seed"][results[0]["seed"]]
        want = np.array([ref[k] for k in SUMMARY_KEYS])
        diagnoses = [
            Diagnosis("your DS is mean RC x mean IS: average the per-route DS instead - a product of means is not "
                      "a mean of products.", variant=_summary_variant(results, "ds_product"), atol=1e-6),
            Diagnosis("the rates are means of per-route rates: divide the total count by the total km driven "
                      "(one short route with one collision must not dominate).",
                      variant=_summary_variant(results, "per_route_rate"), atol=1e-6),
            Diagnosis("the rates divide by the routes' lengths: divide by the km actually driven, "
                      "sum(completed_m) / 1000.", variant=_summary_variant(results, "route_km"), atol=1e-6),
            Diagnosis("your rates are per METRE: completed_m is in metres, the table's unit is per km - divide by "
                      "sum(completed_m) / 1000.", variant=_summary_variant(results, "per_m"), atol=1e-9),
            Diagnosis("your rates are counts: divide the count of each kind by the km driven, "
                      "sum(completed_m) / 1000.", variant=_summary_variant(results, "counts"), atol=1e-6),
        ]
        expect_array(got, want, f"{what}: [{', '.join(SUMMARY_KEYS)}]", atol=1e-6, axes=("key",),
                     diagnoses=diagnoses)
