"""The paper's ablations (Tables 2 and 3) and its safety-factor figure (Fig. 4), reproduced in minitown.

    python -m interfuser_lite reproduce                      # the full plan, local engine, 2 workers
    python -m interfuser_lite reproduce --plan               # what would run, each row's jobs done, the cost
    python -m interfuser_lite reproduce --from-scratch       # the paper's protocol (--plan prints its cost)
    python -m interfuser_lite reproduce --fast               # every stage tiny (the test in `make test`);
                                                             # its toy tables go to runs/reproduce-fast
    python -m interfuser_lite reproduce --scheduler tcp://host:8786   # the same plan on a Dask cluster

The plan, in data-flow order:
1. data: the training and validation sets of the recipe (`generate --resume`, deterministic);
2. train: one model per ablation variant (paper Tables 2 and 3), the same recipe and the
   same number of steps for every row, the full model's row included (the protocol below);
3. evaluate: every (row, seed, route) in closed loop on the held-out town and weather, and
   every (perception, safety factor, seed, route) of the safety-factor sweep;
4. tables: `results/ablations.json|md` (the paper's layout, ours beside the paper's figure,
   which of its claims hold here) and `results/safety_factor.json|png`.

The protocol (not the paper's): every variant is fine-tuned from the shipped checkpoint
(`plan.PRETRAINED`, its sha256 in the train jobs' keys) for FINE_TUNE_STEPS steps at FINE_TUNE_LR on the
same data with the same recipe; a module the variant removes is dropped, a parameter whose shape it
changes keeps its initialisation, every other parameter and buffer is loaded
(training.fine_tune.init_partial). The full model gets the same fine-tune, so the "InterFuser" row
is the control: the tables measure what each input or design choice is worth to a model adapted with
the same budget, not to one trained from scratch as in the paper. `--from-scratch` is the paper's
protocol (3,000 steps from initialisation); `--plan` prints the cost of both.

Jobs of stages 2 and 3 run on Dask (`dask.distributed`): an embedded local cluster of
`--workers` processes by default (nothing to start), or a running scheduler given by
`--scheduler`. Every job writes its result into the cache (`--cache`) under a key made from
the code version of its stage (`code_version()`: the modules its jobs import), the recipe
and the job's own config (an evaluation's includes the trained model's); a killed run
started again reuses every finished job and never mixes results of different code.
On a cluster the cache and data folders must be on a filesystem the workers share.
Every finished job's JSON (an evaluation, or a training's summary; never a checkpoint) is also written
to `--committed` (COMMITTED, results/reproduce-jobs), keyed as in the cache and read after it: committed
with the repository, it lets a plan cut short continue in a later checkout, a fresh cache, at the same
code version. A variant whose drives are not all done there trains again (its checkpoint is not
committed); training is seeded, and a different set of weights is reported.

A run holds the project's folder lock (`atomic.folder_lock`) on its cache for the whole run and on
its --out while it writes the tables, so a second `reproduce` on the same cache fails at once. The
local engine's status page listens on 127.0.0.1 only (`--dashboard` names another address).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from interfuser_lite import atomic, fast_mode
from interfuser_lite.reproduce.engine import DASHBOARD, open_client, run_eval_job, run_plan, run_train_job
from interfuser_lite.reproduce.paper import CLAIMS, PAPER, ROWS, SWEEP_PERCEPTIONS, VARIANTS, Row
from interfuser_lite.reproduce.plan import (
    FAST,
    FAST_SCRATCH,
    FINE_TUNE_LR,
    FINE_TUNE_STEPS,
    FULL,
    FULL_SCRATCH,
    PRETRAINED,
    REPO,
    CostModel,
    Plan,
    Recipe,
    _hours,
    code_version,
    ensure_data,
    make_plan,
    other_protocol,
    protocol_text,
    read_cached,
    recipe_for,
    stage_modules,
)
from interfuser_lite.reproduce.tables import FORMAT, ablations_md, claims_table, write_results

FULL_OUT = "results"              # the full plan's tables: what lesson 11 and the README show
FAST_OUT = "runs/reproduce-fast"  # the fast plan's toy numbers, kept out of results/
# Every finished job's JSON result (never a checkpoint), keyed as the cache: committed, so that a plan cut
# short continues in a later checkout at the same code version. The fast plan keeps its own under FAST_OUT.
COMMITTED = "results/reproduce-jobs"
FAST_COMMITTED = f"{FAST_OUT}/jobs"


# ----------------------------------------------------------------------------- CLI


def reproduce(out: str | Path | None = None, cache: str | Path = "runs/reproduce", fast: bool = False,
              workers: int = 2, scheduler: str | None = None, rows: list[str] | None = None, sweep: bool = True,
              plan_only: bool = False, progress: bool = True, command: str = "python -m interfuser_lite reproduce",
              dashboard: str = DASHBOARD, from_scratch: bool = False, committed: str | Path | None = None) -> dict:
    """Run (or continue) the whole plan; returns {"plan": counts, cost and each row's progress, "written":
    paths}. `out` None: FULL_OUT, or FAST_OUT for the fast plan; `committed` None: COMMITTED, or
    FAST_COMMITTED for the fast plan."""
    from interfuser_lite.training.run_folder import check_out_path

    out, cache = Path(out if out is not None else FAST_OUT if fast else FULL_OUT), Path(cache)
    committed = Path(committed if committed is not None else FAST_COMMITTED if fast else COMMITTED)
    check_out_path(out, "--out")
    check_out_path(cache, "--cache")
    check_out_path(committed, "--committed")
    recipe = recipe_for(fast, from_scratch)
    chosen = ROWS
    if rows:
        unknown = [r for r in rows if r not in {row.name for row in ROWS}]
        if unknown:
            raise ValueError(f"unknown rows {unknown}; choose from {', '.join(r.name for r in ROWS)}")
        chosen = tuple(r for r in ROWS if r.name in rows)
    with contextlib.ExitStack() as stack:
        if not plan_only:   # the cache is this run's for the whole run: a second reproduce on it stops at once
            cache.mkdir(parents=True, exist_ok=True)
            stack.enter_context(atomic.folder_lock(cache, "reproduce"))
            ensure_data(recipe, workers, progress)
        return _reproduce_locked(recipe, out, cache, committed, chosen, workers, scheduler, sweep, plan_only,
                                 progress, command, dashboard)


def _reproduce_locked(recipe: Recipe, out: Path, cache: Path, committed: Path, chosen: tuple[Row, ...],
                      workers: int, scheduler: str | None, sweep: bool, plan_only: bool, progress: bool,
                      command: str, dashboard: str) -> dict:
    """`reproduce` once its cache is held: plan, run the jobs not done, write the tables."""
    plan = make_plan(recipe, cache, chosen, sweep, committed)
    jobs = plan.jobs()
    cost = CostModel(recipe)
    other = other_protocol(recipe)
    other_jobs = make_plan(other, cache, chosen, sweep, committed).jobs()
    summary = {"protocol": recipe.protocol, "jobs": len(jobs), "done": sum(j.result is not None for j in jobs),
               "cached": sum(j.source == "cache" for j in jobs),
               "committed": sum(j.source == "committed" for j in jobs),
               "train_jobs": len(plan.trains), "eval_jobs": len(jobs) - len(plan.trains), "code": plan.code,
               "estimate_one_core_h": round(cost.remaining_s(jobs, 1) / 3600, 2),
               "estimate_h": round(cost.remaining_s(jobs, workers) / 3600, 2), "workers": workers,
               "other_protocol": other.protocol,
               "other_estimate_h": round(CostModel(other).remaining_s(other_jobs, workers) / 3600, 2),
               "rows": {name: {"jobs": n, "done": done} for name, n, done in plan.progress()}}
    print(f"reproduce: {summary['jobs']} jobs ({summary['train_jobs']} train, {summary['eval_jobs']} evaluate), "
          f"{summary['done']} done ({summary['cached']} cached, {summary['committed']} committed in {committed}); "
          f"code {plan.code}", file=sys.stderr)
    print(f"reproduce: protocol {protocol_text(recipe)}: about {_hours(cost.remaining_s(jobs, workers))} left on "
          f"{workers} worker(s); the other, {'--from-scratch' if recipe.init else 'the default'} "
          f"({protocol_text(other)}): about {_hours(CostModel(other).remaining_s(other_jobs, workers))}",
          file=sys.stderr)
    width = max(len(name) for name in summary["rows"])
    for name, row in summary["rows"].items():
        print(f"reproduce:   {name:<{width}}  {row['done']:>3}/{row['jobs']} jobs done", file=sys.stderr)
    if plan_only:
        return {"plan": summary, "written": {}}
    for job in jobs:   # finished before the committed results existed, or in another checkout's cache
        if job.source == "cache" and read_cached(job.committed, job.spec) is None:
            job.commit()
    if summary["done"] < summary["jobs"]:   # everything done: no engine to start
        client = open_client(scheduler, workers, dashboard)
        print(f"reproduce: the Dask status page is {client.dashboard_link}", file=sys.stderr)
        try:
            n = len(client.scheduler_info().get("workers", {})) or workers
            run_plan(plan, client, n, progress)
        finally:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None and not scheduler:
                cluster.close()
    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        if out.resolve() != cache.resolve():   # one folder for both: its lock is already held
            stack.enter_context(atomic.folder_lock(out, "reproduce"))
        written = write_results(plan, out, command)
    print(f"reproduce: the tables are in {out}"
          + (" (the fast plan's toy numbers, not this project's results)" if recipe in (FAST, FAST_SCRATCH) else ""),
          file=sys.stderr)
    return {"plan": summary, "written": {k: str(v) for k, v in written.items()}}


def add_commands(subparsers) -> None:
    p = subparsers.add_parser("reproduce", help="the paper's ablation tables and safety-factor sweep, end to end",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=None, help="where ablations.json|md and safety_factor.json|png go "
                   f"(default: {FULL_OUT}, or {FAST_OUT} with --fast)")
    p.add_argument("--cache", default="runs/reproduce", help="finished jobs, keyed by code version and config "
                   "(default: runs/reproduce)")
    p.add_argument("--committed", default=None, help="finished jobs' JSON results (no checkpoints), keyed as the "
                   "cache and read after it; every finished job is written there too, to be committed "
                   f"(default: {COMMITTED}, or {FAST_COMMITTED} with --fast)")
    p.add_argument("--from-scratch", action="store_true", help="the paper's protocol: every variant trained "
                   f"{FULL_SCRATCH.train['max_steps']} steps from initialisation (default: fine-tuned "
                   f"{FINE_TUNE_STEPS} steps at lr {FINE_TUNE_LR:g} from {PRETRAINED}); --plan prints both costs")
    p.add_argument("--fast", action="store_true", help="every stage tiny: the committed sample, 2 steps, "
                   "1 route, 40 steps a drive (also INTERFUSER_FAST=1)")
    p.add_argument("--workers", type=int, default=2, help="local engine: worker processes, one thread each "
                   "(default: 2)")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. "
                   "tcp://10.0.0.1:8786 (default: an embedded local cluster)")
    p.add_argument("--rows", default=None, help="comma-separated subset of the paper's rows (default: all): "
                   + ", ".join(r.name for r in ROWS))
    p.add_argument("--no-sweep", action="store_true", help="skip the safety-factor sweep")
    p.add_argument("--plan", action="store_true", help="print the plan, what is cached and the cost; run nothing")
    p.add_argument("--dashboard", default=DASHBOARD, help="address of the local engine's Dask status page (no "
                   f"login; default: {DASHBOARD}, this machine only, any free port); e.g. 0.0.0.0:8787 to open "
                   "it to the network")
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    command = " ".join(["python -m interfuser_lite", *sys.argv[1:]])   # as typed: the results say how they were made
    result = reproduce(out=args.out, cache=args.cache, fast=args.fast or fast_mode(), workers=args.workers,
                       scheduler=args.scheduler, rows=args.rows.split(",") if args.rows else None,
                       sweep=not args.no_sweep, plan_only=args.plan, command=command, dashboard=args.dashboard,
                       from_scratch=args.from_scratch, committed=args.committed)
    print(json.dumps(result))
    return 0


__all__ = ["PAPER", "ROWS", "VARIANTS", "CLAIMS", "SWEEP_PERCEPTIONS", "Row", "Recipe", "FULL", "FAST",
           "FULL_SCRATCH", "FAST_SCRATCH", "FINE_TUNE_STEPS", "FINE_TUNE_LR", "PRETRAINED", "COMMITTED",
           "FAST_COMMITTED", "other_protocol", "protocol_text",
           "REPO", "FORMAT", "CostModel", "Plan", "code_version", "stage_modules", "make_plan",
           "recipe_for", "ensure_data", "open_client", "run_plan", "run_train_job", "run_eval_job", "reproduce",
           "write_results", "ablations_md", "claims_table"]
