"""Benchmark: wall time of `evaluate` for the expert on town05's 10 short routes x 3 seeds.

Target <= 300 s on the 2-core course machine. Prints one JSON object with the wall
time, the per-route median, and the resulting DS / RC (the acceptance numbers).
Usage: python benchmarks/expert_eval.py [--workers 2] [--routes short] [--seeds 0,1,2]
"""
from __future__ import annotations

import argparse
import json
import os
import time

from interfuser_lite.evaluate import evaluate_routes, parse_seeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--routes", default="short")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rep = evaluate_routes("expert", "town05", args.routes, parse_seeds(args.seeds), None, workers=args.workers,
                   progress=False)
    wall = time.perf_counter() - t0
    sim_s = sum(r["duration_s"] for r in rep["results"])
    mean = rep["aggregate"]["mean"]
    print(json.dumps({"benchmark": "expert_eval", "routes": len(rep["routes"]), "seeds": rep["seeds"],
                      "workers": args.workers, "wall_s": round(wall, 1), "target_wall_s": 300,
                      "simulated_s": round(sim_s, 1), "realtime_factor": round(sim_s / wall, 1),
                      "DS": round(mean["DS"], 2), "RC": round(mean["RC"], 2), "IS": round(mean["IS"], 3)}))


if __name__ == "__main__":
    main()
