"""The paper's ablations (tables 3 and 4) and its safety-factor figure, reproduced in minitown.

    python -m interfuser_lite reproduce                      # the full plan, local engine, 2 workers
    python -m interfuser_lite reproduce --plan               # what would run, what is cached, the cost
    python -m interfuser_lite reproduce --fast --out /tmp/r  # every stage tiny (the test in `make test`)
    python -m interfuser_lite reproduce --scheduler tcp://host:8786   # the same plan on a Dask cluster

The plan, in data-flow order:
1. data: the training and validation sets of the recipe (`generate --resume`, deterministic);
2. train: one model per ablation variant (paper tables 3 and 4), the same recipe and the
   same number of steps for every row, the full model's row included;
3. evaluate: every (row, seed, route) in closed loop on the held-out town and weather, and
   every (perception, safety factor, seed, route) of the safety-factor sweep;
4. tables: `results/ablations.json|md` (the paper's layout, ours beside the paper's figure,
   which of its claims hold here) and `results/safety_factor.json|png`.

Jobs of stages 2 and 3 run on Dask (`dask.distributed`): an embedded local cluster of
`--workers` processes by default (nothing to start), or a running scheduler given by
`--scheduler`. Every job writes its result into the cache (`--cache`) under a key made from
the code version of its stage (`code_version()`: the modules its jobs import), the recipe
and the job's own config (an evaluation's includes the trained model's); a killed run
started again reuses every finished job and never mixes results of different code.
On a cluster the cache and data folders must be on a filesystem the workers share.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import hashlib
import json
import logging
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from interfuser_lite import atomic, fast_mode

REPO = Path(__file__).resolve().parent.parent
FORMAT = "interfuser_lite.reproduce"
VERSION = 1


# ----------------------------------------------------------------------------- the paper's rows
# Each row: (DS, RC, IS [%], collisions static, pedestrian, vehicle, red light, agent blocked
# [per km]), mean and std over 3 runs on CARLA's Town05 Long (InterFuser, tables 3 and 4).
PAPER_COLUMNS = ("DS", "RC", "IS", "collision_static_per_km", "collision_pedestrian_per_km",
                 "collision_vehicle_per_km", "red_light_per_km", "agent_blocked_per_km")


def _paper(*cells: tuple[float, float]) -> dict[str, tuple[float, float]]:
    row = dict(zip(PAPER_COLUMNS, cells))
    row["IS"] = (row["IS"][0] / 100, row["IS"][1] / 100)   # printed in %, kept in [0, 1] as ours
    return row


PAPER: dict[str, dict[str, tuple[float, float]]] = {
    "F": _paper((40.3, 4.3), (99.9, 0.0), (40.3, 5.2), (0.09, 0.01), (0.04, 0.01), (0.11, 0.02), (0.09, 0.02),
                (0, 0)),
    "F+Li": _paper((47.2, 0.9), (96.6, 1.1), (48.9, 2.9), (0.06, 0.01), (0.02, 0.02), (0.09, 0.02), (0.10, 0.02),
                   (0, 0)),
    "F+LR": _paper((43.0, 5.4), (98.0, 2.7), (43.2, 6.2), (0.05, 0.01), (0.01, 0), (0.09, 0.03), (0.12, 0.03),
                   (0, 0)),
    "F+LR+Fc": _paper((46.4, 3.1), (97.1, 5.0), (48.5, 3.3), (0.07, 0.01), (0.01, 0.01), (0.10, 0.02),
                      (0.04, 0.02), (0.02, 0.02)),
    "F+LR+Li": _paper((49.2, 0.7), (89.6, 0.7), (55.3, 2.8), (0.01, 0.01), (0, 0), (0.09, 0.05), (0.10, 0.02),
                      (0.04, 0.02)),
    "F+LR+Fc+Li": _paper((51.6, 3.4), (88.9, 2.5), (58.6, 5.2), (0.01, 0.01), (0, 0), (0.09, 0.05), (0.02, 0.02),
                         (0.07, 0.01)),
    "No sensr/pos embd": _paper((48.6, 4.7), (91.7, 2.4), (52.6, 6.1), (0.05, 0.04), (0.01, 0.01), (0.11, 0.10),
                                (0.05, 0.01), (0.08, 0.1)),
    "Concatenated input": _paper((21.5, 7.6), (97.2, 3.9), (21.5, 8.6), (0.06, 0), (0.03, 0.02), (0.26, 0.05),
                                 (0.20, 0.02), (0, 0.01)),
    "No attn btw views": _paper((46.8, 6.6), (94.1, 3.5), (49.6, 9.8), (0.07, 0.01), (0.01, 0.01), (0.10, 0.02),
                                (0.04, 0.02), (0.01, 0.01)),
    "No safety contrl": _paper((43.9, 4.7), (96.3, 5.2), (45.6, 5.9), (0.05, 0.03), (0.02, 0.01), (0.13, 0.10),
                               (0.10, 0.02), (0.08, 0.2)),
}
PAPER["InterFuser"] = PAPER["F+LR+Fc+Li"]   # table 4's last row is table 3's last row


@dataclass(frozen=True)
class Row:
    """One row of the paper's tables: which model variant, driven by which speed rule."""

    name: str                  # the paper's label (PAPER's key)
    table: str                 # "sensors" (table 3) or "design" (table 4)
    variant: str               # the trained model (VARIANTS' key): rows may share one
    controller: str = "lp"     # "none" = the "No safety contrl" row


# ModelConfig overrides of each trained variant (model/config.py has the switches).
VARIANTS: dict[str, dict] = {
    "F": {"sensors": ["front"]},
    "F+Li": {"sensors": ["front", "lidar"]},
    "F+LR": {"sensors": ["front", "left", "right"]},
    "F+LR+Fc": {"sensors": ["front", "left", "right", "focus"]},
    "F+LR+Li": {"sensors": ["front", "left", "right", "lidar"]},
    "full": {},
    "no-embedding": {"use_sensor_embedding": False, "use_position_encoding": False},
    "concat": {"concat_views": True},
    "view-mask": {"view_mask": True},
}
ROWS: tuple[Row, ...] = (
    Row("F", "sensors", "F"), Row("F+Li", "sensors", "F+Li"), Row("F+LR", "sensors", "F+LR"),
    Row("F+LR+Fc", "sensors", "F+LR+Fc"), Row("F+LR+Li", "sensors", "F+LR+Li"),
    Row("F+LR+Fc+Li", "sensors", "full"),
    Row("No sensr/pos embd", "design", "no-embedding"), Row("Concatenated input", "design", "concat"),
    Row("No attn btw views", "design", "view-mask"), Row("No safety contrl", "design", "full", "none"),
    Row("InterFuser", "design", "full"),
)
SWEEP_PERCEPTIONS = ("oracle", "model")   # ground truth; the shipped checkpoint (load_pretrained)

# The paper's claims, as comparisons of our rows: (claim, better row, worse row, column, higher is better).
CLAIMS: tuple[tuple[str, str, str, str, bool], ...] = (
    ("LiDAR adds to the front camera", "F+Li", "F", "DS", True),
    ("the side views add to the front camera", "F+LR", "F", "DS", True),
    ("the focus view cuts red-light infractions", "F+LR+Fc", "F+LR", "red_light_per_km", False),
    ("LiDAR adds to the three cameras", "F+LR+Li", "F+LR", "DS", True),
    ("all four inputs beat F+LR+Li", "F+LR+Fc+Li", "F+LR+Li", "DS", True),
    ("sensor and position embeddings help", "InterFuser", "No sensr/pos embd", "DS", True),
    ("separate view tokens beat one concatenated image", "InterFuser", "Concatenated input", "DS", True),
    ("attention between views helps", "InterFuser", "No attn btw views", "DS", True),
    ("the safety controller adds DS", "InterFuser", "No safety contrl", "DS", True),
)


# ----------------------------------------------------------------------------- the recipe
@dataclass(frozen=True)
class Recipe:
    """Everything that decides the results: data, training, evaluation (one per plan)."""

    train_data: dict           # data.GenerateConfig fields of the training set
    val_data: dict             # ... and of the validation set
    train_root: str            # where they live (relative to the repository)
    val_root: str
    train: dict                # train.TrainConfig fields shared by every variant
    town: str = "town05"       # held out: no training frame comes from it
    routes: str = "short"
    seeds: tuple[int, ...] = (0, 1, 2)
    weather: str = "dusk"      # held out too
    max_routes: int | None = None
    max_eval_steps: int | None = None
    factors: tuple[float, ...] = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
    generate: bool = True      # False: the data sets are committed (the fast plan's sample)


GOAL_LOOKAHEAD_M = 20.0     # the shipped checkpoint's goal rule (datasets/pretrained/README.md)

FULL = Recipe(
    train_data=dict(towns=["town01", "town02", "town03", "town04"], weathers=["train"], frames=20000, seed=0,
                    recovery_noise_hz=0.5, goal_lookahead_m=GOAL_LOOKAHEAD_M),
    val_data=dict(towns=["town05"], weathers=["test"], frames=2000, seed=1, goal_lookahead_m=GOAL_LOOKAHEAD_M),
    train_root=f"datasets/minitown-g{GOAL_LOOKAHEAD_M:g}", val_root=f"datasets/minitown-val-g{GOAL_LOOKAHEAD_M:g}",
    # From scratch, a fixed step count (not a time budget: steps make the rows reproducible).
    train=dict(preset="lite", epochs=10, batch_size=32, lr=1e-3, max_steps=3000, workers=0, threads=1, device="cpu",
               val_every=1000, seed=0, balance_traffic=True, turn_weight=2.0, log_every=50),
)
FAST = Recipe(
    train_data={}, val_data={}, train_root="datasets/sample", val_root="datasets/sample", generate=False,
    train=dict(preset="lite", epochs=1, batch_size=4, lr=1e-3, max_steps=2, workers=0, threads=1, seed=0,
               log_every=1),
    seeds=(0, 1), max_routes=1, max_eval_steps=40, factors=(0.5, 1.0, 2.0),
)


def recipe_for(fast: bool) -> Recipe:
    return FAST if fast else FULL


# ----------------------------------------------------------------------------- versions and keys
# What each stage's jobs import (with what they import lazily, inside functions: the data set,
# the sensors, preprocessing): a change to any of these modules is a new version of that stage.
STAGE_IMPORTS = {"train": ("interfuser_lite.train", "interfuser_lite.data", "interfuser_lite.preprocess",
                           "interfuser_lite.bev"),
                 "eval": ("interfuser_lite.evaluate", "interfuser_lite.agent", "interfuser_lite.model",
                          "interfuser_lite.sensors", "interfuser_lite.preprocess", "interfuser_lite.bev")}


@functools.lru_cache(maxsize=None)
def stage_modules(stage: str) -> tuple[str, ...]:
    """The package's source files (relative paths) that a fresh process imports to run `stage`'s
    jobs: found by importing them in a subprocess, so nothing this process imported counts."""
    code = ("import sys, importlib, json\n"
            f"for m in {STAGE_IMPORTS[stage]!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted({getattr(m, '__file__', None) or '' for m in list(sys.modules.values())})))")
    files = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                      cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO))).stdout)
    pkg = Path(__file__).resolve().parent
    return tuple(sorted(Path(f).resolve().relative_to(pkg).as_posix() for f in files
                        if f and Path(f).resolve().is_relative_to(pkg)))


def code_version(stage: str = "eval") -> str:
    """sha256 (16 hex digits) of the source of every module `stage`'s jobs import (stage_modules):
    a changed model, world or controller is a new version, and no cached result of another
    version is ever used; an edit to a lesson, a check or a drawing changes nothing."""
    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for rel in stage_modules(stage):
        h.update(rel.encode() + b"\0" + (pkg / rel).read_bytes() + b"\0")
    return h.hexdigest()[:16]


PRETRAINED = "datasets/pretrained/interfuser_lite.pt"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def job_key(spec: dict) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def _write_json(path: Path, obj) -> None:
    """Whole or not at all (atomic.py): a killed job leaves no half-written result."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, json.dumps(obj, indent=1))


def read_cached(path: Path, spec: dict) -> dict | None:
    """A cached job's result if it was made by exactly this spec (code version included), else None."""
    try:
        entry = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (json.JSONDecodeError, UnicodeDecodeError):
        print(f"reproduce: {path} is damaged; its job runs again", file=sys.stderr)
        return None
    if not isinstance(entry, dict) or entry.get("spec") != spec:
        return None
    return entry.get("result")


# ----------------------------------------------------------------------------- jobs (run on workers)
def run_train_job(spec: dict, cache: str) -> dict:
    """Train one variant; returns {"checkpoint": path, "best": validation metrics, "wall_s"}."""
    import torch

    from interfuser_lite.train import TrainConfig, train

    torch.set_num_threads(int(spec["train"].get("threads") or 1))
    out = Path(cache) / "train" / f"{spec['variant']}-{job_key(spec)}"
    out.mkdir(parents=True, exist_ok=True)
    cfg = TrainConfig(**spec["train"], data=str(REPO / spec["train_root"]), val=str(REPO / spec["val_root"]),
                      out=str(out / "run"), model_overrides=spec["overrides"],
                      resume=(out / "run" / "last.pt").exists())
    t0 = time.perf_counter()
    with open(out / "worker.log", "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        result = train(cfg)   # its log lines and bars in the job's folder, not interleaved on the console
    summary = {"checkpoint": str(out / "run" / "model.pt"), "steps": result["steps"],
               "best": result["best"], "wall_s": round(time.perf_counter() - t0, 1)}
    _write_json(out / "job.json", {"spec": spec, "result": summary})
    return summary


def run_eval_job(spec: dict, cache: str, trained: dict | None = None) -> dict:
    """Drive one route on one seed; returns the route's metrics (world.metrics) and the wall time."""
    from interfuser_lite.evaluate import make_agent, sensor_rig_for
    from interfuser_lite.world.runner import run_route

    options = {k: v for k, v in spec["agent_options"].items() if k != "checkpoint_sha256"}
    if trained is not None:
        options["checkpoint"] = trained["checkpoint"]
    elif "checkpoint" in options:
        options["checkpoint"] = str(REPO / options["checkpoint"])
    t0 = time.perf_counter()
    agent = make_agent(spec["agent"], **options)
    r = run_route(spec["town"], spec["route"], agent, spec["seed"], spec["weather"], sensor_rig=sensor_rig_for(agent),
                  events=True, max_steps=spec["max_steps"])
    result = dict(r.metrics, wall_s=round(time.perf_counter() - t0, 1))
    _write_json(Path(cache) / "eval" / f"{job_key(spec)}.json", {"spec": spec, "result": result})
    return result


# ----------------------------------------------------------------------------- the plan
@dataclass
class Job:
    kind: str                  # "train" or "eval"
    spec: dict
    path: Path                 # its cache file
    needs: str | None = None   # the train job (variant) an eval job waits for
    result: dict | None = None
    future: object = None


@dataclass
class Plan:
    recipe: Recipe
    code: str
    cache: Path
    trains: dict[str, Job] = field(default_factory=dict)                  # variant -> job
    ablations: dict[str, list[Job]] = field(default_factory=dict)         # row name -> eval jobs
    sweep: dict[tuple[str, float], list[Job]] = field(default_factory=dict)   # (perception, factor) -> jobs

    def jobs(self) -> list[Job]:
        evals = [j for js in self.ablations.values() for j in js] + [j for js in self.sweep.values() for j in js]
        unique = {id(j): j for j in [*self.trains.values(), *evals]}
        return list(unique.values())


def _route_names(recipe: Recipe) -> list[str]:
    from interfuser_lite.evaluate import resolve_routes

    names = resolve_routes(recipe.town, recipe.routes)
    return names[:recipe.max_routes] if recipe.max_routes else names


def _data_fingerprint(root: Path) -> dict:
    """The data set a model trains on, by its manifest's config (the generating code included)."""
    from interfuser_lite.data import load_manifest

    return load_manifest(root)["config"]


def make_plan(recipe: Recipe, cache: Path, rows: tuple[Row, ...] = ROWS, sweep: bool = True) -> Plan:
    """Every job of the recipe, each with its cache path and any result already there."""
    plan = Plan(recipe, code_version("eval"), cache)
    train_code = code_version("train")
    data = {"train": _data_fingerprint(REPO / recipe.train_root), "val": _data_fingerprint(REPO / recipe.val_root)}
    goal_rule = float(data["train"].get("goal_lookahead_m", 0.0))
    routes = _route_names(recipe)
    evals: dict[str, Job] = {}

    def eval_job(agent: str, options: dict, seed: int, route: str, needs: str | None) -> Job:
        spec = {"stage": "eval", "code": plan.code, "agent": agent, "agent_options": options, "needs": needs,
                "trained": plan.trains[needs].spec if needs else None, "town": recipe.town, "route": route,
                "seed": seed, "weather": recipe.weather, "max_steps": recipe.max_eval_steps}
        key = job_key(spec)
        if key not in evals:
            path = cache / "eval" / f"{key}.json"
            evals[key] = Job("eval", spec, path, needs, read_cached(path, spec))
        return evals[key]

    for row in rows:
        if row.variant not in plan.trains:
            overrides = dict(VARIANTS[row.variant], goal_lookahead_m=goal_rule)
            spec = {"stage": "train", "code": train_code, "variant": row.variant, "overrides": overrides,
                    "train": recipe.train, "train_root": recipe.train_root, "val_root": recipe.val_root, "data": data}
            path = cache / "train" / f"{row.variant}-{job_key(spec)}" / "job.json"
            plan.trains[row.variant] = Job("train", spec, path, None, read_cached(path, spec))
        options = {"controller": row.controller, "safety_factor": 1.0, "threads": 1}
        plan.ablations[row.name] = [eval_job("interfuser", options, s, r, row.variant)
                                    for s in recipe.seeds for r in routes]
    if sweep:
        shipped = _sha256(REPO / PRETRAINED)   # the shipped weights are part of the model sweep's key
        for perception in SWEEP_PERCEPTIONS:
            agent = "oracle" if perception == "oracle" else "interfuser"
            for f in recipe.factors:
                options = {"controller": "lp", "safety_factor": float(f), "threads": 1}
                if perception == "model":
                    options["checkpoint"] = PRETRAINED
                    options["checkpoint_sha256"] = shipped
                plan.sweep[(perception, float(f))] = [eval_job(agent, options, s, r, None)
                                                      for s in recipe.seeds for r in routes]
    return plan


# ----------------------------------------------------------------------------- cost
# Prior cost of a job on one core [s] before any has finished here, measured on this project's
# 2-core machine: a lite training step of batch 32 on one thread (1.0-1.3 s), a town05 short
# route with the model (30 routes in 12 min on 2 workers) and with ground truth (30 in 83 s).
PRIOR_S = {"train_step": 1.3, "eval_model": 50.0, "eval_oracle": 3.0}


def _cost_kind(job: Job) -> str:
    if job.kind == "train":
        return "train"
    return "eval_oracle" if job.spec["agent"] == "oracle" else "eval_model"


class CostModel:
    """Seconds each pending job will take: the mean of finished jobs of its kind, else the prior."""

    def __init__(self, recipe: Recipe):
        steps = recipe.train.get("max_steps") or 3000
        self.prior = {"train": steps * PRIOR_S["train_step"], "eval_model": PRIOR_S["eval_model"],
                      "eval_oracle": PRIOR_S["eval_oracle"]}
        self.seen: dict[str, list[float]] = {}

    def observe(self, job: Job, wall_s: float) -> None:
        self.seen.setdefault(_cost_kind(job), []).append(wall_s)

    def seconds(self, job: Job) -> float:
        seen = self.seen.get(_cost_kind(job))
        return sum(seen) / len(seen) if seen else self.prior[_cost_kind(job)]

    def remaining_s(self, jobs: list[Job], workers: int) -> float:
        return sum(self.seconds(j) for j in jobs if j.result is None) / max(1, workers)


def _hours(seconds: float) -> str:
    m = int(round(seconds / 60))
    return f"{m // 60} h {m % 60:02d} min" if m >= 60 else f"{m} min"


# ----------------------------------------------------------------------------- the engine
def open_client(scheduler: str | None, workers: int):
    """A Dask client: of the cluster at `scheduler`, or of an embedded local cluster of
    `workers` single-threaded processes (nothing to start by hand; no dashboard)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster)


def run_plan(plan: Plan, client, workers: int, progress: bool = True) -> None:
    """Submit every job without a cached result (train jobs first) and wait for all of them."""
    from dask.distributed import as_completed

    cache = str(plan.cache)
    cost = CostModel(plan.recipe)
    jobs = plan.jobs()
    pending = [j for j in jobs if j.result is None]
    for job in pending:
        if job.kind == "train":
            job.future = client.submit(run_train_job, job.spec, cache, key=f"train-{job_key(job.spec)}",
                                       priority=10, pure=False)
    for job in pending:
        if job.kind == "eval":
            trained = plan.trains[job.needs] if job.needs else None
            dep = None if trained is None else (trained.future if trained.result is None else trained.result)
            job.future = client.submit(run_eval_job, job.spec, cache, dep, key=f"eval-{job_key(job.spec)}",
                                       priority=1 if job.needs else 5, pure=False)
    by_future = {j.future.key: j for j in pending}
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(pending), desc="reproduce", unit="job", disable=not progress)
    bar.set_postfix_str(f"left ~{_hours(cost.remaining_s(jobs, workers))}")
    try:
        for future in as_completed([j.future for j in pending]):
            job = by_future[future.key]
            job.result = future.result()   # a failed job raises here, with the worker's traceback
            cost.observe(job, float(job.result.get("wall_s", 0.0)))
            bar.update(1)
            bar.set_postfix_str(f"left ~{_hours(cost.remaining_s(jobs, workers))}")
    finally:
        bar.close()


# ----------------------------------------------------------------------------- tables and figure
def _report(jobs: list[Job], recipe: Recipe, label: str, extra: dict) -> dict:
    """The evaluate-report layout (evaluate.evaluate), so lesson 10/11 readers take it as is."""
    from interfuser_lite.world.metrics import aggregate

    results = [j.result for j in jobs]
    return {"agent": jobs[0].spec["agent"], "label": label, "town": recipe.town,
            "routes": sorted({j.spec["route"] for j in jobs}), "seeds": list(recipe.seeds), "weather": recipe.weather,
            "events": True, **extra, "aggregate": aggregate(results), "results": results}


def _cell(key: str, ours: tuple[float, float], paper: tuple[float, float] | None) -> str:
    digits = 2 if key == "IS" or key.endswith("_per_km") else 1
    text = f"{ours[0]:.{digits}f} ± {ours[1]:.{digits}f}"
    return text + (f" ({paper[0]:.{digits}f})" if paper else "")


def claims_table(rows: dict[str, dict]) -> list[tuple[str, str, str]]:
    """(claim, verdict, our figures) for each of CLAIMS whose two rows we have. The verdict is
    "holds", "reversed", or "within noise (one std)" when the means differ by at most the larger std."""
    out = []
    for claim, better, worse, key, higher in CLAIMS:
        if better not in rows or worse not in rows:
            continue
        (mb, sb), (mw, sw) = ((rows[n]["aggregate"]["mean"][key], rows[n]["aggregate"]["std"][key])
                              for n in (better, worse))
        diff = (mb - mw) if higher else (mw - mb)
        if abs(mb - mw) <= max(sb, sw):
            verdict = "within noise (one std)"
        else:
            verdict = "holds" if diff > 0 else "reversed"
        out.append((claim, verdict, f"{better} {mb:.2f} vs {worse} {mw:.2f} {key}"))
    return out


def ablations_md(doc: dict) -> str:
    from interfuser_lite.evaluate import TABLE_COLUMNS

    rows = doc["rows"]
    head = "| | " + " | ".join(t for _k, t in TABLE_COLUMNS) + " |\n| --- |" + " ---: |" * len(TABLE_COLUMNS)
    parts = [f"# The paper's ablations in minitown\n\nMade by `{doc['command']}` at commit {doc['commit']} "
             f"(code version {doc['code']}). Each cell: ours, mean ± std over seeds {doc['recipe']['seeds']}, "
             f"and in brackets the paper's mean (CARLA Town05 Long). {doc['recipe']['town']}, "
             f"{doc['recipe']['routes']} routes, weather {doc['recipe']['weather']}; DS, RC in %, IS in [0, 1], "
             "infractions per km.\n"]
    for table, title in (("sensors", "Table 3: sensor inputs"), ("design", "Table 4: embeddings, fusion, safety")):
        lines = [f"## {title}\n", head]
        for row in ROWS:
            if row.table != table or row.name not in rows:
                continue
            agg = rows[row.name]["aggregate"]
            cells = [_cell(k, (agg["mean"][k], agg["std"][k]), PAPER[row.name].get(k)) for k, _t in TABLE_COLUMNS]
            lines.append(f"| {row.name} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines) + "\n")
    claims = claims_table(rows)
    if claims:
        parts.append("## The paper's claims here\n\n| claim | here | figures |\n| --- | --- | --- |\n"
                     + "\n".join(f"| {c} | {v} | {f} |" for c, v, f in claims) + "\n")
    trained = doc.get("trained", {})
    if trained:
        parts.append("## Trained variants\n\n| variant | steps | train wall [min] | val waypoint L1 [m] | "
                     "val detection F1 |\n| --- | ---: | ---: | ---: | ---: |\n"
                     + "\n".join(f"| {v} | {t['steps']} | {t['wall_s'] / 60:.1f} | "
                                 f"{(t['best'] or {}).get('waypoint_l1_m', float('nan')):.3f} | "
                                 f"{(t['best'] or {}).get('detection_f1', float('nan')):.3f} |"
                                 for v, t in trained.items()) + "\n")
    return "\n".join(parts)


def plot_sweep(doc: dict, path: Path) -> None:
    """DS, RC and IS against the safety factor, one line per perception (the paper's appendix figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for (key, title, scale), ax in zip((("DS", "driving score [%]", 1), ("RC", "route completion [%]", 1),
                                        ("IS", "infraction score [%]", 100)), axes):
        for perception, sweep in doc["sweeps"].items():
            f = sorted(sweep, key=float)
            m = [sweep[x]["aggregate"]["mean"][key] * scale for x in f]
            s = [sweep[x]["aggregate"]["std"][key] * scale for x in f]
            ax.errorbar([100 * float(x) for x in f], m, yerr=s, marker="o", capsize=3, label=perception)
        ax.set(xlabel="safety factor [%]", title=title)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"safety-factor sweep: {doc['recipe']['town']} {doc['recipe']['routes']}, "
                 f"weather {doc['recipe']['weather']}, seeds {doc['recipe']['seeds']}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_results(plan: Plan, out: Path, command: str) -> dict[str, Path]:
    """results/ablations.json|md and results/safety_factor.json|png from the finished plan."""
    recipe = plan.recipe
    meta = {"format": FORMAT, "version": VERSION, "code": plan.code, "commit": _commit(), "command": command,
            "recipe": json.loads(json.dumps(asdict(recipe)))}
    written = {}
    if plan.ablations:
        rows = {name: _report(jobs, recipe, name, {"variant": jobs[0].needs,
                                                   "controller": jobs[0].spec["agent_options"]["controller"]})
                for name, jobs in plan.ablations.items()}
        trained = {v: j.result for v, j in plan.trains.items()}
        doc = {**meta, "rows": rows, "trained": trained}
        _write_json(out / "ablations.json", doc)
        md = atomic.write_text(out / "ablations.md", ablations_md(doc))
        written.update(ablations_json=out / "ablations.json", ablations_md=md)
    if plan.sweep:
        sweeps: dict[str, dict] = {}
        for (perception, f), jobs in plan.sweep.items():
            sweeps.setdefault(perception, {})[f"{f:g}"] = _report(jobs, recipe, f"{perception}, factor {f:g}",
                                                                  {"perception": perception, "safety_factor": f})
        doc = {**meta, "sweeps": sweeps}
        _write_json(out / "safety_factor.json", doc)
        plot_sweep(doc, out / "safety_factor.png")
        written.update(safety_factor_json=out / "safety_factor.json", safety_factor_png=out / "safety_factor.png")
    return written


# ----------------------------------------------------------------------------- data stage
def ensure_data(recipe: Recipe, workers: int, progress: bool = True) -> None:
    """Generate (or finish, or verify) the recipe's data sets; the fast plan's are committed."""
    from interfuser_lite.data import GenerateConfig, generate, parse_weathers

    for root, fields in ((recipe.train_root, recipe.train_data), (recipe.val_root, recipe.val_data)):
        path = REPO / root
        if not recipe.generate:
            if not (path / "manifest.json").exists():
                raise FileNotFoundError(f"{path} is missing; `make test` (or `python -m interfuser_lite sample "
                                        f"--out {root}`) makes it")
            continue
        cfg = dict(fields, weathers=parse_weathers(",".join(fields["weathers"])))
        generate(GenerateConfig(**cfg), path, workers=workers, resume=True, progress=progress)


# ----------------------------------------------------------------------------- CLI
def reproduce(out: str | Path = "results", cache: str | Path = "runs/reproduce", fast: bool = False,
              workers: int = 2, scheduler: str | None = None, rows: list[str] | None = None, sweep: bool = True,
              plan_only: bool = False, progress: bool = True, command: str = "python -m interfuser_lite reproduce"
              ) -> dict:
    """Run (or continue) the whole plan; returns {"plan": counts and cost, "written": paths}."""
    recipe = recipe_for(fast)
    chosen = ROWS
    if rows:
        unknown = [r for r in rows if r not in {row.name for row in ROWS}]
        if unknown:
            raise ValueError(f"unknown rows {unknown}; choose from {', '.join(r.name for r in ROWS)}")
        chosen = tuple(r for r in ROWS if r.name in rows)
    if not plan_only:
        ensure_data(recipe, workers, progress)
    plan = make_plan(recipe, Path(cache), chosen, sweep)
    jobs = plan.jobs()
    cost = CostModel(recipe)
    summary = {"jobs": len(jobs), "cached": sum(j.result is not None for j in jobs),
               "train_jobs": len(plan.trains), "eval_jobs": len(jobs) - len(plan.trains), "code": plan.code,
               "estimate_one_core_h": round(cost.remaining_s(jobs, 1) / 3600, 2),
               "estimate_h": round(cost.remaining_s(jobs, workers) / 3600, 2), "workers": workers}
    print(f"reproduce: {summary['jobs']} jobs ({summary['train_jobs']} train, {summary['eval_jobs']} evaluate), "
          f"{summary['cached']} cached; about {_hours(cost.remaining_s(jobs, workers))} left on {workers} "
          f"worker(s) (code {plan.code})", file=sys.stderr)
    if plan_only:
        return {"plan": summary, "written": {}}
    if summary["cached"] < summary["jobs"]:   # everything cached: no engine to start
        client = open_client(scheduler, workers)
        try:
            n = len(client.scheduler_info().get("workers", {})) or workers
            run_plan(plan, client, n, progress)
        finally:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None and not scheduler:
                cluster.close()
    written = write_results(plan, Path(out), command)
    return {"plan": summary, "written": {k: str(v) for k, v in written.items()}}


def add_commands(subparsers) -> None:
    p = subparsers.add_parser("reproduce", help="the paper's ablation tables and safety-factor sweep, end to end",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results", help="where ablations.json|md and safety_factor.json|png go "
                   "(default: results)")
    p.add_argument("--cache", default="runs/reproduce", help="finished jobs, keyed by code version and config "
                   "(default: runs/reproduce)")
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
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    command = "python -m interfuser_lite reproduce " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else \
        "python -m interfuser_lite reproduce"
    result = reproduce(out=args.out, cache=args.cache, fast=args.fast or fast_mode(), workers=args.workers,
                       scheduler=args.scheduler, rows=args.rows.split(",") if args.rows else None,
                       sweep=not args.no_sweep, plan_only=args.plan, command=command.strip())
    print(json.dumps(result))
    return 0


__all__ = ["PAPER", "ROWS", "VARIANTS", "CLAIMS", "Recipe", "FULL", "FAST", "code_version", "make_plan",
           "reproduce", "write_results", "ablations_md", "claims_table"]

