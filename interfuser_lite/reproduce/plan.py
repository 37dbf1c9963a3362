"""The plan: the recipe, one job per (variant) training and per (row or sweep point, seed, route)
drive, each with a cache key made of its stage's code version and its config; the cost model."""
from __future__ import annotations

import functools
import hashlib
import json
import os
import subprocess
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from interfuser_lite import atomic
from interfuser_lite.reproduce.paper import ROWS, SWEEP_PERCEPTIONS, VARIANTS, Row

REPO = Path(__file__).resolve().parents[2]
PACKAGE = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- the recipe
@dataclass(frozen=True)
class Recipe:
    """Everything that decides the results: data, training, evaluation (one per plan)."""

    train_data: dict           # data.GenerateConfig fields of the training set
    val_data: dict             # ... and of the validation set
    train_root: str            # where they live (relative to the repository)
    val_root: str
    train: dict                # training.config.TrainConfig fields shared by every variant
    town: str = "town05"       # held out: no training frame comes from it
    routes: str = "short"
    seeds: tuple[int, ...] = (0, 1, 2)
    weather: str = "dusk"      # held out too
    max_routes: int | None = None
    max_eval_steps: int | None = None
    factors: tuple[float, ...] = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
    generate: bool = True      # False: the data sets are committed (the fast plan's sample)
    init: str | None = None    # the checkpoint (relative to the repository) every variant starts from
                               # (training.fine_tune.init_partial); None: from initialisation
    model: dict = field(default_factory=dict)   # ModelConfig fields every variant shares

    @property
    def protocol(self) -> str:
        return "fine-tuned" if self.init else "from scratch"


PRETRAINED = "datasets/pretrained/interfuser_lite.pt"   # interfuser_lite.model.PRETRAINED_PATH, in the keys
# The fine-tuned protocol's budget. PROVISIONAL until measured: issue 31 asks for the smallest budget
# after which the full model's fine-tune drives as well as the shipped checkpoint (and the variants
# stop changing much); 300 steps (about 10 one-core minutes a variant) at 0.3x the from-scratch
# learning rate, so that the shipped weights are adapted, not overwritten. First measurement (the control
# row's recipe, town05 short, dusk, seeds 0-2, `evaluate --lockstep 10`): 300 steps at 3e-4 drive DS
# 80.5 +- 1.5, the shipped checkpoint 80.3 +- 5.1, 300 at 1e-4 73.8 +- 4.6 (datasets/pretrained/README.md,
# "Issue 32, second step"); fewer steps are not yet measured.
FINE_TUNE_STEPS = 300
FINE_TUNE_LR = 3e-4
# The shipped checkpoint reads the goal after the target too (goal_points 2; datasets/pretrained/README.md,
# v18): every fine-tuned variant keeps that input, so the full model loads every tensor of the checkpoint.
SHIPPED_MODEL = {"goal_points": 2}

FULL_SCRATCH = Recipe(
    # The shipped checkpoint's last data, the lapse recovery set (`make data`'s config, so that an existing
    # set is reused): the offset set's drives never leave the lane far enough to teach the way back
    # (datasets/pretrained/README.md, "Route following").
    train_data=dict(towns=["town01", "town02", "town03", "town04"], weathers=["train"], frames=20000, seed=0,
                    recovery_noise_hz=0.5, recovery_noise_mode="lapse"),
    val_data=dict(towns=["town05"], weathers=["test"], frames=2000, seed=1),
    train_root="datasets/minitown-lapse", val_root="datasets/minitown-val",
    # From scratch, a fixed step count (not a time budget: steps make the rows reproducible), with the
    # shipped checkpoint's loss and augmentation switches (its night augmentation, lamps kept lit, included).
    train=dict(preset="lite", epochs=10, batch_size=32, lr=1e-3, max_steps=3000, workers=0, threads=1, device="cpu",
               val_every=1000, seed=0, balance_traffic=True, turn_weight=2.0, map_object_power=0.5,
               map_negative_weight=3.0, night_augment=0.3, log_every=50),
)
# The default: the same data and recipe, every variant (the full model, the control, included) fine-tuned
# from the shipped checkpoint.
FULL = replace(FULL_SCRATCH, train=dict(FULL_SCRATCH.train, max_steps=FINE_TUNE_STEPS, lr=FINE_TUNE_LR),
               init=PRETRAINED, model=SHIPPED_MODEL)
FAST = Recipe(
    train_data={}, val_data={}, train_root="datasets/sample", val_root="datasets/sample", generate=False,
    train=dict(preset="lite", epochs=1, batch_size=4, lr=FINE_TUNE_LR, max_steps=2, workers=0, threads=1, seed=0,
               log_every=1),
    seeds=(0, 1), max_routes=1, max_eval_steps=40, factors=(0.5, 1.0, 2.0), init=PRETRAINED, model=SHIPPED_MODEL,
)
FAST_SCRATCH = replace(FAST, train=dict(FAST.train, lr=1e-3), init=None, model={})


def recipe_for(fast: bool, from_scratch: bool = False) -> Recipe:
    """The plan's recipe: the fine-tuned protocol (the default) or the paper's, from scratch."""
    if fast:
        return FAST_SCRATCH if from_scratch else FAST
    return FULL_SCRATCH if from_scratch else FULL


def protocol_text(recipe: Recipe) -> str:
    """The protocol in words: how every variant is trained."""
    steps, lr = recipe.train["max_steps"], recipe.train["lr"]
    if recipe.init:
        return f"fine-tuned: every variant {steps} steps at lr {lr:g} from {recipe.init}"
    return f"from scratch: every variant {steps} steps at lr {lr:g} from initialisation"


def other_protocol(recipe: Recipe) -> Recipe:
    """The same plan under the other protocol (what `--plan` prices beside the chosen one)."""
    fast = recipe in (FAST, FAST_SCRATCH)
    return recipe_for(fast, from_scratch=recipe.init is not None)


# ----------------------------------------------------------------------------- versions and keys
# What each stage's jobs import (with what they import lazily, inside functions: the data set,
# the sensors, preprocessing): a change to any of these modules is a new version of that stage.
STAGE_IMPORTS = {"train": ("interfuser_lite.training.cli", "interfuser_lite.data", "interfuser_lite.preprocess",
                           "interfuser_lite.bev"),
                 "eval": ("interfuser_lite.evaluate", "interfuser_lite.driving.agent", "interfuser_lite.model",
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
    pkg = PACKAGE
    return tuple(sorted(Path(f).resolve().relative_to(pkg).as_posix() for f in files
                        if f and Path(f).resolve().is_relative_to(pkg)))


def code_version(stage: str = "eval") -> str:
    """sha256 (16 hex digits) of the source of every module `stage`'s jobs import (stage_modules):
    a changed model, world or controller is a new version, and no cached result of another
    version is ever used; an edit to a lesson, a check or a drawing changes nothing."""
    pkg = PACKAGE
    h = hashlib.sha256()
    for rel in stage_modules(stage):
        h.update(rel.encode() + b"\0" + (pkg / rel).read_bytes() + b"\0")
    return h.hexdigest()[:16]


def job_key(spec: dict) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def _write_json(path: Path, obj) -> None:
    """Whole or not at all (atomic.py): a killed job leaves no half-written result."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, json.dumps(obj, indent=1))


def read_cached(path: Path | None, spec: dict) -> dict | None:
    """A cached job's result if it was made by exactly this spec (code version included), else None."""
    if path is None:
        return None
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


# ----------------------------------------------------------------------------- the plan
@dataclass
class Job:
    kind: str                  # "train" or "eval"
    spec: dict
    path: Path                 # its cache file
    needs: str | None = None   # the train job (variant) an eval job waits for
    result: dict | None = None
    future: object = None
    committed: Path | None = None   # its file in the committed results (None: the plan has none)
    source: str | None = None       # where its result came from: "cache", "committed" or None (to run)
    previous: dict | None = None    # a train job that runs again for its checkpoint: its committed result

    def load(self) -> Job:
        """Its result from the cache, else from the committed results (a second, read-only level)."""
        for source, path in (("cache", self.path), ("committed", self.committed)):
            self.result = read_cached(path, self.spec)
            if self.result is not None:
                self.source = source
                break
        return self

    def commit(self) -> None:
        """Its finished result into the committed results too (atomic: whole or not at all)."""
        if self.committed is not None and self.result is not None:
            _write_json(self.committed, {"spec": self.spec, "result": self.result})


def train_dir(cache: str | Path, spec: dict) -> Path:
    """A train job's folder in the cache: its run (run/model.pt, the checkpoint its drives load) and job.json."""
    return Path(cache) / "train" / f"{spec['variant']}-{job_key(spec)}"


def trained_checkpoint(cache: str | Path, spec: dict) -> Path:
    """The model a train job (`spec`) leaves in the cache: what its variant's drives load."""
    return train_dir(cache, spec) / "run" / "model.pt"


@dataclass
class Plan:
    recipe: Recipe
    code: str
    cache: Path
    committed: Path | None = None   # the committed job results (COMMITTED), read after the cache
    trains: dict[str, Job] = field(default_factory=dict)                  # variant -> job
    ablations: dict[str, list[Job]] = field(default_factory=dict)         # row name -> eval jobs
    sweep: dict[tuple[str, float], list[Job]] = field(default_factory=dict)   # (perception, factor) -> jobs

    def jobs(self) -> list[Job]:
        evals = [j for js in self.ablations.values() for j in js] + [j for js in self.sweep.values() for j in js]
        unique = {id(j): j for j in [*self.trains.values(), *evals]}
        return list(unique.values())

    def progress(self) -> list[tuple[str, int, int]]:
        """(row or sweep perception, its jobs, how many are done: cached or committed), in table order;
        a row's jobs are its variant's training and its drives."""
        out = [(name, 1 + len(jobs), (self.trains[jobs[0].needs].result is not None)
                + sum(j.result is not None for j in jobs)) for name, jobs in self.ablations.items()]
        for perception in dict.fromkeys(p for p, _f in self.sweep):
            jobs = [j for (p, _f), js in self.sweep.items() if p == perception for j in js]
            out.append((f"sweep, {perception}", len(jobs), sum(j.result is not None for j in jobs)))
        return out


def _route_names(recipe: Recipe) -> list[str]:
    from interfuser_lite.evaluate import resolve_routes

    names = resolve_routes(recipe.town, recipe.routes)
    return names[:recipe.max_routes] if recipe.max_routes else names


def _data_fingerprint(root: Path, fields: dict, generated: bool) -> dict:
    """The data set a model trains on, by its manifest's config (the generating code included); for a
    set the recipe generates and that is not there yet, the config its manifest will hold, so that
    `--plan` works on a fresh clone and the keys do not change once the data exist."""
    from interfuser_lite.data import code_fingerprint, load_manifest

    if generated and not (root / "manifest.json").exists():
        return asdict(replace(_generate_config(fields), code=code_fingerprint()))
    return load_manifest(root)["config"]


def _generate_config(fields: dict):
    """The data.GenerateConfig of a recipe's data set fields (weathers by name or split)."""
    from interfuser_lite.data import GenerateConfig, parse_weathers

    return GenerateConfig(**dict(fields, weathers=parse_weathers(",".join(fields["weathers"]))))


def make_plan(recipe: Recipe, cache: Path, rows: tuple[Row, ...] = ROWS, sweep: bool = True,
              committed: Path | None = None) -> Plan:
    """Every job of the recipe, each with its cache path and any result already there (in the cache or
    in the committed results). Checkpoints are never committed: a variant whose training is done but
    whose checkpoint is not in this cache trains again when any of its drives is still to run."""
    from interfuser_lite.data import sha256_file
    from interfuser_lite.driving.config import DrivingConfig

    plan = Plan(recipe, code_version("eval"), cache, committed)
    train_code = code_version("train")
    data = {"train": _data_fingerprint(REPO / recipe.train_root, recipe.train_data, recipe.generate),
            "val": _data_fingerprint(REPO / recipe.val_root, recipe.val_data, recipe.generate)}
    goal_rule = float(data["train"].get("goal_lookahead_m", 0.0))
    routes = _route_names(recipe)
    evals: dict[str, Job] = {}

    def eval_job(agent: str, options: dict, seed: int, route: str, needs: str | None) -> Job:
        spec = {"stage": "eval", "code": plan.code, "agent": agent, "agent_options": options, "needs": needs,
                "trained": plan.trains[needs].spec if needs else None, "town": recipe.town, "route": route,
                "seed": seed, "weather": recipe.weather, "max_steps": recipe.max_eval_steps}
        key = job_key(spec)
        if key not in evals:
            evals[key] = Job("eval", spec, cache / "eval" / f"{key}.json", needs,
                             committed=committed / "eval" / f"{key}.json" if committed else None).load()
        return evals[key]

    # the starting checkpoint by content: new shipped weights are new models, never the cached ones
    init = {"checkpoint": recipe.init, "sha256": sha256_file(REPO / recipe.init)} if recipe.init else None

    for row in rows:
        if row.variant not in plan.trains:
            overrides = dict(recipe.model, **VARIANTS[row.variant], goal_lookahead_m=goal_rule)
            spec = {"stage": "train", "code": train_code, "variant": row.variant, "overrides": overrides,
                    "train": recipe.train, "init": init, "train_root": recipe.train_root,
                    "val_root": recipe.val_root, "data": data}
            name = train_dir(cache, spec).name
            plan.trains[row.variant] = Job("train", spec, train_dir(cache, spec) / "job.json",
                                           committed=committed / "train" / f"{name}.json" if committed else None
                                           ).load()
        options = asdict(DrivingConfig(controller=row.controller))
        plan.ablations[row.name] = [eval_job("interfuser", options, s, r, row.variant)
                                    for s in recipe.seeds for r in routes]
    for variant, job in plan.trains.items():
        waiting = any(j.result is None for js in plan.ablations.values() for j in js if j.needs == variant)
        if job.result is not None and waiting and not trained_checkpoint(cache, job.spec).exists():
            job.previous, job.result, job.source = job.result, None, None
    if sweep:
        shipped = sha256_file(REPO / PRETRAINED)   # the shipped weights are part of the model sweep's key
        for perception in SWEEP_PERCEPTIONS:
            agent = "oracle" if perception == "oracle" else "interfuser"
            for f in recipe.factors:
                checkpoint = PRETRAINED if perception == "model" else None
                options = asdict(DrivingConfig(controller="lp", safety_factor=float(f), checkpoint=checkpoint))
                if perception == "model":
                    options["checkpoint_sha256"] = shipped
                plan.sweep[(perception, float(f))] = [eval_job(agent, options, s, r, None)
                                                      for s in recipe.seeds for r in routes]
    return plan


# ----------------------------------------------------------------------------- cost
# Prior cost of a job on one core [s] before any has finished here, measured on this project's
# 2-core machines: a lite training step of batch 32 on one thread, end to end (2.1 s on the AMD
# EPYC one, benchmarks/model.py), a town05 short route with the shipped model, which completes
# its routes (v19: 30 routes in about 15 min on 2 workers; benchmarks/closed_loop.py, ten whole
# routes: 619 CPU s) and with ground truth (30 in 83 s).
PRIOR_S = {"train_step": 2.1, "eval_model": 60.0, "eval_oracle": 3.0}


def _cost_kind(job: Job) -> str:
    if job.kind == "train":
        return "train"
    return "eval_oracle" if job.spec["agent"] == "oracle" else "eval_model"


class CostModel:
    """Seconds each pending job will take: the mean of finished jobs of its kind, else the prior."""

    def __init__(self, recipe: Recipe):
        steps = recipe.train["max_steps"]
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


# ----------------------------------------------------------------------------- data stage
def ensure_data(recipe: Recipe, workers: int, progress: bool = True) -> None:
    """Generate (or finish, or verify) the recipe's data sets; the fast plan's are committed."""
    from interfuser_lite.data import generate

    for root, fields in ((recipe.train_root, recipe.train_data), (recipe.val_root, recipe.val_data)):
        path = REPO / root
        if not recipe.generate:
            if not (path / "manifest.json").exists():
                raise FileNotFoundError(f"{path} is missing; `make test` (or `python -m interfuser_lite sample "
                                        f"--out {root}`) makes it")
            continue
        generate(_generate_config(fields), path, workers=workers, resume=True, progress=progress)
