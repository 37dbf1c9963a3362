"""Diagnosis of a learned driver: which of its outputs breaks the drive.

Evaluates one checkpoint in closed loop three ways, with the same controller, routes,
seeds and weather:
  model            the learned agent as it drives (waypoints, objects, traffic: the model's);
  model waypoints  the model's waypoints, the true objects and traffic (route following alone);
  model objects    the true waypoints, the model's objects and traffic (perception alone);
and the oracle (all true) as the upper bound. Prints one JSON object (per mix: DS, RC, IS
means and std over seeds, end reasons, infractions per km) and, with --out, writes
diagnosis.json and diagnosis.md there.

The logic: `interfuser_lite.driver_diagnosis`.

Usage:
  python benchmarks/diagnose_driver.py --checkpoint datasets/pretrained/interfuser_lite.pt \
      --routes short --seeds 0 --weather dusk --workers 2 --out runs/diagnosis
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from interfuser_lite import atomic
from interfuser_lite.driver_diagnosis import MIXES, diagnose, markdown
from interfuser_lite.evaluate import parse_seeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=None, help="a checkpoint file (default: the committed pretrained one)")
    ap.add_argument("--routes", default="short", help="town05 routes: short, long, all or a comma list (default short)")
    ap.add_argument("--seeds", default="0", help="comma list (default 0)")
    ap.add_argument("--weather", default="dusk", help="a held-out weather (default dusk)")
    ap.add_argument("--controller", default="lp", choices=("lp", "reference", "none"), help="default lp")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="route processes (default 2)")
    ap.add_argument("--max-routes", type=int, default=None, help="only the first N routes (default all)")
    ap.add_argument("--out", default=None, help="folder for diagnosis.json and diagnosis.md (default: none)")
    ap.add_argument("--agents", default=",".join(agent for _, agent in MIXES),
                    help="comma list, a subset of: " + ", ".join(agent for _, agent in MIXES) + " (default: all)")
    args = ap.parse_args()
    agents = [a for a in args.agents.split(",") if a]
    unknown = set(agents) - {agent for _, agent in MIXES}
    if unknown:
        ap.error(f"unknown --agents {sorted(unknown)}; choose from {[agent for _, agent in MIXES]}")
    t0 = time.perf_counter()
    result = diagnose(args.checkpoint, args.routes, parse_seeds(args.seeds), args.weather, args.controller,
                      args.workers, args.max_routes, agents=agents)
    summary = {"benchmark": "diagnose_driver", "checkpoint": result["checkpoint"], "weather": args.weather,
               "seeds": result["seeds"], "wall_s": round(time.perf_counter() - t0, 1), "mixes": {
                   m["mix"]: {**{k: round(m["aggregate"]["mean"][k], 2) for k in ("DS", "RC", "IS")},
                              "DS_std": round(m["aggregate"]["std"]["DS"], 2), "end_reasons": m["end_reasons"]}
                   for m in result["mixes"]}}
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, text in (("diagnosis.json", json.dumps(result, indent=2)), ("diagnosis.md", markdown(result))):
            atomic.write_text(out / name, text)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
