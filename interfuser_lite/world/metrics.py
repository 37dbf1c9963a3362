"""Leaderboard 1.0 metrics: per route RC, IS, DS; aggregates over routes and seeds.

Per route:  RC = 100 x completed route distance / route length  (in [0, 100])
            IS = prod over penalised events of their penalty x (1 - outside_pct / 100)
            DS = RC x IS
Aggregates: each of DS, RC, IS averaged over the routes of one seed (so mean DS is not
mean RC x mean IS), and outside_pct too (the share of each route driven off its lanes, a
penalty as large as a collision for a driver that hugs the kerb); infractions per km =
count / km driven (completed distance) over all routes of a seed; then mean and standard
deviation over seeds.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.infractions import (
    AGENT_BLOCKED,
    COLLISION_PEDESTRIAN,
    COLLISION_STATIC,
    COLLISION_VEHICLE,
    PENALTY,
    RED_LIGHT,
    ROUTE_DEVIATION,
    ROUTE_TIMEOUT,
    STOP_SIGN,
)

PER_KM_KINDS = (COLLISION_STATIC, COLLISION_PEDESTRIAN, COLLISION_VEHICLE, RED_LIGHT, STOP_SIGN, AGENT_BLOCKED,
                ROUTE_DEVIATION, ROUTE_TIMEOUT)


def route_scores(event_kinds: list[str], completed_m: float, route_length_m: float, outside_m: float) -> dict:
    """RC, IS, DS of one route from its event kinds and distances [m]."""
    if route_length_m <= 0:
        raise ValueError(f"route_length_m must be positive, got {route_length_m}")
    rc = 100.0 * float(np.clip(completed_m / route_length_m, 0.0, 1.0))
    score = 1.0
    for kind in event_kinds:
        score *= PENALTY.get(kind, 1.0)
    outside_pct = 100.0 * float(np.clip(outside_m / route_length_m, 0.0, 1.0))
    score *= 1.0 - outside_pct / 100.0
    return {"RC": rc, "IS": score, "DS": rc * score, "outside_pct": outside_pct}


def aggregate(results: list[dict]) -> dict:
    """results: dicts with keys seed, DS, RC, IS, completed_m, events (list of {kind,...}).

    Returns {"per_seed": {seed: {...}}, "mean": {...}, "std": {...}} with DS/RC/IS and
    `<kind>_per_km` for every kind of PER_KM_KINDS, and outside_pct (0 for a result without it).
    """
    if not results:
        raise ValueError("no route results to aggregate")
    by_seed: dict[int, list[dict]] = {}
    for r in results:
        by_seed.setdefault(int(r["seed"]), []).append(r)
    per_seed = {}
    for seed, rs in sorted(by_seed.items()):
        km = max(sum(r["completed_m"] for r in rs) / 1000.0, 1e-6)
        row = {k: float(np.mean([r[k] for r in rs])) for k in ("DS", "RC", "IS")}
        row["outside_pct"] = float(np.mean([r.get("outside_pct", 0.0) for r in rs]))
        for kind in PER_KM_KINDS:
            row[f"{kind}_per_km"] = sum(1 for r in rs for e in r["events"] if e["kind"] == kind) / km
        row["km"] = km
        row["routes"] = len(rs)
        per_seed[seed] = row
    keys = list(next(iter(per_seed.values())).keys())
    mean = {k: float(np.mean([row[k] for row in per_seed.values()])) for k in keys}
    std = {k: float(np.std([row[k] for row in per_seed.values()])) for k in keys}
    return {"per_seed": per_seed, "mean": mean, "std": std}
