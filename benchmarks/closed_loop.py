"""Throughput of the learned closed loop on one core: simulated seconds per second and routes per
core-hour of `evaluate --agent interfuser --controller lp`, split into sensors, preprocessing, model,
controller and the rest (the world, metrics, agent glue).

    python benchmarks/closed_loop.py [--routes short-03,short-05] [--seeds 0] [--max-steps 300]
                                     [--weather dusk] [--runs 3] [--against REV] [--lockstep N]

Every measurement is a fresh process (`OMP_NUM_THREADS=1`, `--threads 1`) that runs the stable
entry point, `python -m interfuser_lite evaluate ... --workers 1`, on the fixed routes and seeds,
each route capped at `--max-steps` world steps (20 Hz; 300 = 15 simulated s). The split comes
from this tree's `interfuser_lite/compute_split.py`, loaded by path and wrapped around the same
public functions in either tree (`SensorRig.__call__`, `preprocess.crop_views/lidar_bev/
to_model_input`, `InterFuserLite.forward`, `SafetyController.plan_speed/act`); a function a tree
lacks is left out of its split (`untimed`).

Figures: CPU seconds of the process (`time.process_time`, which counts only this process, so the
other jobs of a shared machine inflate it less than the wall clock) and wall seconds, both over
the `evaluate` call alone (imports excluded, agent construction and model loading included).
`routes_per_core_hour` = 3600 x routes / CPU s of these capped routes: a full route is longer,
so compare it between trees, not with whole-route figures (`--max-steps 0` drives whole routes).

`--against REV` also runs git revision REV's code (from `git archive`) the same way, alternating
(REV, here, REV, here ...) `--runs` times each, and reports the medians, here's speed-up over REV
and whether every route's metrics are identical (`same_metrics`; floating-point changes such as
batched inference may legitimately alter them - see tests/test_closed_loop_speed.py).
Prints one JSON object.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
METRIC_KEYS = ("DS", "RC", "IS", "duration_s", "completed_m", "driven_m", "outside_pct", "end_reason")


def _compute_split():
    """This tree's `interfuser_lite/compute_split.py`, loaded by path, so that the same timers
    wrap whichever interfuser_lite PYTHONPATH gives (REV's lacks the module)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_compute_split", REPO / "interfuser_lite" / "compute_split.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ComputeSplit


def worker(args: argparse.Namespace) -> dict:
    """One measurement in this process, with the interfuser_lite that PYTHONPATH gives."""
    import torch

    import interfuser_lite.driving.agent  # noqa: F401 - evaluate imports these lazily: not timed as a drive's cost
    import interfuser_lite.model  # noqa: F401
    from interfuser_lite.__main__ import main as cli

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="closed-loop-") as out:
        argv = ["evaluate", "--agent", "interfuser", "--controller", "lp", "--town", "town05",
                "--routes", args.routes, "--seeds", args.seeds, "--weather", args.weather, "--threads", "1",
                "--workers", "1", "--out", out]
        if args.max_steps:
            argv += ["--max-steps", str(args.max_steps)]
        if args.lockstep > 1:
            argv += ["--lockstep", str(args.lockstep)]
        load = os.getloadavg()[0]
        real_stdout, sys.stdout = sys.stdout, io.StringIO()   # evaluate prints its table
        try:
            with _compute_split()() as split:
                rc = cli(argv)
        finally:
            sys.stdout = real_stdout
        if rc:
            raise SystemExit(f"evaluate failed (exit {rc}) with {' '.join(argv)}")
        report = json.loads((Path(out) / "results.json").read_text())
    results = report["results"]
    sim_s = sum(r["duration_s"] for r in results)
    return {"cpu_s": sum(split.cpu_s.values()), "wall_s": sum(split.wall_s.values()), "sim_s": sim_s,
            "routes": len(results), "split_cpu_s": split.cpu_s, "split_wall_s": split.wall_s, "untimed": split.untimed,
            "load_average_1min_before": load,
            "metrics": [{k: r.get(k) for k in ("route", "seed", *METRIC_KEYS)} | {"infractions": len(r["events"])}
                        for r in results]}


def measure(root: Path, args: argparse.Namespace, lockstep: int = 1) -> dict:
    """`worker` in a fresh process on the tree at `root`."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--routes", args.routes, "--seeds", args.seeds,
           "--weather", args.weather, "--max-steps", str(args.max_steps), "--lockstep", str(lockstep)]
    # PYTHONPATH puts that tree's package before the editable install of this one.
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "INTERFUSER_FAST": "0"}
    out = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"the benchmark failed in {root}:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def summary(runs: list[dict]) -> dict:
    """Medians over runs: throughput and the split (CPU seconds per simulated second)."""
    med = lambda xs: statistics.median(xs)   # noqa: E731
    cpu, wall, sim, routes = (med([r[k] for r in runs]) for k in ("cpu_s", "wall_s", "sim_s", "routes"))
    cats = sorted({k for r in runs for k in r["split_cpu_s"]})
    return {
        "sim_s_per_cpu_s": round(sim / cpu, 3),
        "sim_s_per_wall_s": round(sim / wall, 3),
        "routes_per_core_hour": round(3600 * routes / cpu, 1),
        "cpu_s": [round(r["cpu_s"], 2) for r in runs],
        "wall_s": [round(r["wall_s"], 2) for r in runs],
        "split_cpu_ms_per_sim_s": {k: round(1000 * med([r["split_cpu_s"].get(k, 0.0) for r in runs]) / sim, 1)
                                   for k in cats},
        "split_share": {k: round(med([r["split_cpu_s"].get(k, 0.0) for r in runs]) / cpu, 3) for k in cats},
        "untimed": runs[0]["untimed"],
        "load_average_1min_before": [round(r["load_average_1min_before"], 2) for r in runs],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--routes", default="short-03,short-05", help="town05 routes (comma list)")
    parser.add_argument("--seeds", default="0", help="seeds (comma list)")
    parser.add_argument("--weather", default="dusk")
    parser.add_argument("--max-steps", type=int, default=300, help="world steps per route (20 Hz); 0: whole routes")
    parser.add_argument("--runs", type=int, default=3, help="fresh processes per tree (medians over them)")
    parser.add_argument("--against", default=None, metavar="REV", help="also run git revision REV, alternating")
    parser.add_argument("--lockstep", type=int, default=1, help="this tree's routes driven N at a time, perception "
                        "batched (evaluate --lockstep; REV runs batch 1)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.max_steps < 0 or args.runs < 1:
        parser.error("--max-steps must be >= 0 (0: whole routes) and --runs >= 1")
    if args.worker:
        print(json.dumps(worker(args)))
        return
    setup = {"routes": args.routes, "seeds": args.seeds, "weather": args.weather, "max_steps": args.max_steps,
             "runs": args.runs, "lockstep": args.lockstep, "threads": 1, "cpus": os.cpu_count()}
    if not args.against:
        here = summary([measure(REPO, args, args.lockstep) for _ in range(args.runs)])
        print(json.dumps({"setup": setup, "here": here}, indent=2))
        return
    with tempfile.TemporaryDirectory(prefix="closed-loop-rev-") as tmp:
        tree = subprocess.run(["git", "-C", str(REPO), "archive", args.against], capture_output=True)
        if tree.returncode:
            parser.error(f"--against {args.against}: not a git revision here ({tree.stderr.decode().strip()})")
        tarfile.open(fileobj=io.BytesIO(tree.stdout)).extractall(tmp, filter="data")
        runs: dict[str, list[dict]] = {"rev": [], "here": []}
        for i in range(args.runs):
            for name, root in (("rev", Path(tmp)), ("here", REPO)):
                runs[name].append(measure(root, args, args.lockstep if name == "here" else 1))
                print(f"run {i + 1}/{args.runs} {name}: {runs[name][-1]['cpu_s']:.1f} CPU s", file=sys.stderr)
    rev, here = summary(runs["rev"]), summary(runs["here"])
    same = all(r["metrics"] == runs["rev"][0]["metrics"] for r in runs["rev"] + runs["here"])
    print(json.dumps({"setup": setup, "rev": args.against, "rev_figures": rev, "here": here,
                      "speedup_routes_per_core_hour": round(here["routes_per_core_hour"]
                                                            / rev["routes_per_core_hour"], 3),
                      "speedup_sim_s_per_wall_s": round(here["sim_s_per_wall_s"] / rev["sim_s_per_wall_s"], 3),
                      "same_metrics": same, "metrics_here": runs["here"][0]["metrics"],
                      "metrics_rev": runs["rev"][0]["metrics"]}, indent=2))


if __name__ == "__main__":
    main()
