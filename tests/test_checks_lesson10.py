"""Lesson 10's checks (interfuser_lite.checks.lesson10): each passes the reference, reports the stub as not
attempted, and fails plausible wrong answers with its intended message.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.checks import lesson10
from interfuser_lite.world import metrics
from interfuser_lite.world.infractions import PENALTY

PER_KM = ("collision_static", "collision_pedestrian", "collision_vehicle", "red_light", "agent_blocked")


def _route_scores(event_kinds, completed_m, route_length_m, outside_m, kind="ok"):
    rc = 100.0 * completed_m / route_length_m
    if kind != "no_clip":
        rc = min(max(rc, 0.0), 100.0)
    kinds = set(event_kinds) if kind == "unique" else event_kinds
    if kind == "added":
        score = 1.0 - sum(1.0 - PENALTY.get(k, 1.0) for k in kinds)
    else:
        score = float(np.prod([PENALTY.get(k, 1.0) for k in kinds]))
    if kind != "no_outside":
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
            dist = sum(r["route_length_m"] for r in results) / 1000.0 if kind == "route_km" else km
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
