"""Lesson 10's checks (interfuser_lite.checks.lesson10): each passes the reference, reports the stub as not
attempted, and fails plausible wrong answers with its intended message.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
Below them, one test per diagnosed mistake (the rows of docs/CHECKS.md): it feeds the check that
wrong answer and asserts the outcome and the mistake its "Likely mistake" line names.
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed as _likely  # the shared diagnosis assertion

from interfuser_lite.checks import lesson10
from interfuser_lite.world import metrics
from interfuser_lite.world.infractions import PENALTY

PER_KM = ("collision_static", "collision_pedestrian", "collision_vehicle", "red_light", "agent_blocked")


def _route_scores(event_kinds, completed_m, route_length_m, outside_m, kind="ok"):
    rc = 100.0 * completed_m / route_length_m
    if kind != "no_clip":
        rc = min(max(rc, 0.0), 100.0)
    if kind == "fraction":
        rc /= 100.0
    kinds = set(event_kinds) if kind == "unique" else event_kinds
    default = 0.0 if kind == "zero_default" else 1.0
    if kind in ("added", "added_clipped"):
        score = 1.0 - sum(1.0 - PENALTY.get(k, 1.0) for k in kinds)
        score = max(score, 0.0) if kind == "added_clipped" else score
    else:
        score = float(np.prod([PENALTY.get(k, default) for k in kinds]))
    if kind == "percent_not_scaled":
        score *= 1.0 - 100.0 * min(outside_m / route_length_m, 1.0)
    elif kind != "no_outside":
        score *= 1.0 - min(outside_m / route_length_m, 1.0)
    return {"RC": rc, "IS": score, "DS": rc * score}


def _rs(kind):
    return lambda *a: _route_scores(*a, kind=kind)


def _summarize(results, kind="ok"):
    km = sum(r["completed_m"] for r in results) / 1000.0
    out = {k: float(np.mean([r[k] for r in results])) for k in ("DS", "RC", "IS")}
    if kind == "ds_product":
        out["DS"] = out["RC"] * out["IS"]
    for name in PER_KM:
        if kind == "per_route_rate":
            rates = [sum(e["kind"] == name for e in r["events"]) / (r["completed_m"] / 1000) for r in results]
            out[f"{name}_per_km"] = float(np.mean(rates))
        else:
            dist = {"route_km": sum(r["route_length_m"] for r in results) / 1000.0,
                    "per_m": 1000.0 * km, "counts": 1.0}.get(kind, km)
            out[f"{name}_per_km"] = sum(e["kind"] == name for r in results for e in r["events"]) / dist
    return out


def _sm(kind):
    return lambda results: _summarize(results, kind)


CASES = {
    "route_scores": (lambda *a: metrics.route_scores(*a), [
        (_rs("added"), "wrong_values", "multiplied, not added"),
        (_rs("no_outside"), "wrong_values", "outside-lane factor is missing"),
        (_rs("unique"), "wrong_values", "same kind twice"),
        (_rs("no_clip"), "wrong_values", "clipped to [0, 100]"),
    ]),
    "summarize_routes": (_sm("ok"), [
        (_sm("ds_product"), "wrong_values", "mean RC x mean IS"),
        (_sm("per_route_rate"), "wrong_values", "means of per-route rates"),
        (_sm("route_km"), "wrong_values", "km actually driven"),
    ]),
}


def test_the_cases_make_mean_ds_differ_from_mean_rc_times_mean_is():
    results = lesson10._results(11, 10)
    row = metrics.aggregate(results)["per_seed"][0]
    assert abs(row["DS"] - row["RC"] * row["IS"]) > 1.0


# ---------------------------------------------------------------- route_scores: each diagnosed mistake
def test_route_scores_penalties_added():
    _likely(lesson10.check.route_scores(_rs("added")), "wrong_values", "multiplied, not added")
    _likely(lesson10.check.route_scores(_rs("added_clipped")), "wrong_values", "multiplied, not added")


def test_route_scores_outside_factor_missing():
    _likely(lesson10.check.route_scores(_rs("no_outside")), "wrong_values", "outside-lane factor is missing")


def test_route_scores_outside_percentage_not_scaled():
    _likely(lesson10.check.route_scores(_rs("percent_not_scaled")), "wrong_values", "1 - outside_pct / 100")


def test_route_scores_repeated_events_counted_once():
    _likely(lesson10.check.route_scores(_rs("unique")), "wrong_values", "same kind twice")


def test_route_scores_route_ending_event_zeroes_is():
    _likely(lesson10.check.route_scores(_rs("zero_default")), "wrong_values", "the default is 1, not 0")


def test_route_scores_rc_not_clipped():
    _likely(lesson10.check.route_scores(_rs("no_clip")), "wrong_values", "clipped to [0, 100]")


def test_route_scores_rc_as_a_fraction():
    _likely(lesson10.check.route_scores(_rs("fraction")), "wrong_values", "RC is a percentage")


# ---------------------------------------------------------------- summarize_routes: each diagnosed mistake
def test_summarize_routes_ds_product_of_means():
    _likely(lesson10.check.summarize_routes(_sm("ds_product")), "wrong_values", "mean RC x mean IS")


def test_summarize_routes_mean_of_per_route_rates():
    _likely(lesson10.check.summarize_routes(_sm("per_route_rate")), "wrong_values", "means of per-route rates")


def test_summarize_routes_rates_over_route_lengths():
    _likely(lesson10.check.summarize_routes(_sm("route_km")), "wrong_values", "km actually driven")


def test_summarize_routes_rates_per_metre():
    _likely(lesson10.check.summarize_routes(_sm("per_m")), "wrong_values", "per METRE")


def test_summarize_routes_counts_not_rates():
    _likely(lesson10.check.summarize_routes(_sm("counts")), "wrong_values", "your rates are counts")
