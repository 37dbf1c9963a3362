"""Diagnosis of a learned driver: which of its outputs breaks the drive.

`diagnose` evaluates one checkpoint in closed loop in four mixes (`MIXES`), with the same
controller, routes, seeds and weather: the learned agent as it drives; its waypoints with the
true objects and traffic (route following alone); the true waypoints with its objects and
traffic (perception alone); and the oracle (all true), the upper bound. `markdown` tabulates
them. `benchmarks/diagnose_driver.py` runs it from the command line.
"""
from __future__ import annotations

import collections

from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.evaluate import evaluate_routes, results_table

MIXES = (("model", "interfuser"), ("model waypoints + true objects", "interfuser-waypoints"),
         ("true waypoints + model objects", "interfuser-objects"), ("oracle (all true)", "oracle"))


def diagnose(checkpoint: str | None, routes: str = "short", seeds: list[int] | None = None, weather: str = "dusk",
             controller: str = "lp", workers: int = 1, max_routes: int | None = None,
             max_steps: int | None = None, progress: bool = True, agents: list[str] | None = None) -> dict:
    """{"mixes": [{"mix", "agent", "aggregate", "end_reasons", "results"}...], ...} (see module docstring).

    agents: run only these of MIXES' agents (e.g. the two mixes, when the model and the oracle
    rows were measured by `evaluate` already); None: all four."""
    seeds = [0] if seeds is None else seeds
    out = {"checkpoint": checkpoint or "datasets/pretrained/interfuser_lite.pt", "routes": routes, "seeds": seeds,
           "weather": weather, "controller": controller, "mixes": []}
    for label, agent in MIXES:
        if agents is not None and agent not in agents:
            continue
        driving = DrivingConfig(checkpoint=checkpoint, controller=controller)   # (the oracle reads no checkpoint)
        rep = evaluate_routes(agent, "town05", routes, seeds, None, weather=weather, driving=driving,
                       progress=progress, workers=workers, max_routes=max_routes, max_steps=max_steps)
        rep["label"] = label
        ends = collections.Counter(r["end_reason"] for r in rep["results"])
        out["mixes"].append({"mix": label, "agent": agent, "aggregate": rep["aggregate"],
                             "end_reasons": dict(sorted(ends.items())), "report": rep})
    return out


def markdown(result: dict) -> str:
    """`diagnose`'s result as a Markdown table (per mix: DS, RC, IS) and each mix's end reasons."""
    table = results_table([m["report"] for m in result["mixes"]])
    ends = ["", "| Mix | end reasons (routes) |", "| --- | --- |"]
    ends += [f"| {m['mix']} | " + ", ".join(f"{k} {v}" for k, v in m["end_reasons"].items()) + " |"
             for m in result["mixes"]]
    return (f"Checkpoint `{result['checkpoint']}`, controller {result['controller']}.\n\n" + table
            + "\n".join(ends) + "\n")
