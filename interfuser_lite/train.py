"""The trainer: `python -m interfuser_lite train ...` on a CPU, one GPU, or many with torchrun.

    python -m interfuser_lite train --data datasets/minitown --val datasets/minitown-val \
        --preset lite --epochs 4 --out runs/lite
    torchrun --nproc_per_node 2 -m interfuser_lite train ...     # same code, DDP

Recipe (paper appendix C, table 6): AdamW with weight decay 0.05, two
learning rates - the CNN backbones at 0.4x the transformer's (paper: 1e-4 vs 2.5e-4) -
a linear warm-up over the first 5/35 of the steps then a cosine decay, gradient clipping
at norm 10, the paper's loss weights (`losses.py`), augmentation (random scaling 0.9-1.1,
colour jitter) done by the data set. Everything is seeded: the same seed gives the same
metrics on the same machine; `--resume` continues from `last.pt` at an epoch boundary.

Distributed: DistributedDataParallel only when launched by torchrun (env RANK and
WORLD_SIZE set); gloo on CPU, nccl on GPU. A plain `python -m` run never touches the
process group (the reference calls it unconditionally and crashes on one GPU;
`distributed.py`).

The loop, top to bottom: `train` seeds, opens and checks the inputs (`open_inputs`), builds
the model and a `TrainState` (`train_state.py`: what the loop changes, saved and loaded for
--resume), fixes the `Run` (`start_run`: DDP, sampler and loaders from `train_sampling.py`,
step counts), then alternates `run_epoch` and `validate_and_checkpoint` until the epochs,
the steps or the time budget run out. The CLI is built from `TrainConfig`'s fields.

A run directory holds: `last.pt`, `best.pt` (lowest validation loss; full checkpoints;
`--resume` continues from last.pt, mid-epoch too, with the same data order), `model.pt`
(the best weights and config only, what `load_pretrained` reads), `metrics.json` (one
entry per validation), `log.txt`, `curves.png`, `config.json`. `train` holds it for the whole run
(`run_folder.py`: the folder lock; a run there is never replaced without --resume or --force) and
checks every shard of both sets before the first step. Ctrl-C ends the step in progress, saves
it to last.pt and exits 130; a NaN or infinite loss stops the run before its step is taken.

Validation metrics: `interfuser_lite.val_metrics` (the waypoint, detection and traffic numbers
in metrics.json).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from interfuser_lite import atomic, fast_mode
from interfuser_lite.distributed import all_agree, is_distributed, setup_distributed
from interfuser_lite.losses import TARGET_KEYS, total_loss
from interfuser_lite.model import INPUT_KEYS, PRESETS, SENSOR_SUBSETS, InterFuserLite, ModelConfig, count_parameters
from interfuser_lite.model.checkpoint import load_pretrained
from interfuser_lite.options import add_options, cli_values, opt
from interfuser_lite.run_folder import claim_run_folder, run_step, verify_shards
from interfuser_lite.train_sampling import (
    EpochSampler,
    label_arrays,
    prefetch_helps,
    prefetched,
    traffic_pos_weight,
    turn_weights,
)
from interfuser_lite.train_state import (
    NonFiniteLoss,
    Run,
    TrainingStopped,
    TrainState,
    fmt_value,
    log,
    non_finite,
    stop_on_interrupt,
    stopped,
)
from interfuser_lite.val_metrics import evaluate, to_device

WARMUP_FRACTION = 5 / 35  # paper: 5 warm-up epochs of 35
MIN_LR_FRACTION = 0.01  # the cosine decays to 1% of the initial learning rate


RECIPE = "recipe switches not in the paper (default: off, the paper's recipe)"
ABLATIONS = "ablations (paper Tables 2 and 3)"


@dataclass
class TrainConfig:
    """Arguments of a training run. Every field is the CLI flag `--field-name` (its help and
    default written once, in the field: `add_commands` reads them), except the switches on by
    default, whose flags turn them off (`--no-augment`, `--no-prefetch`),
    and `model_overrides`, which has no flag of its own: the ablation flags and
    `--goal-lookahead-m` fill it (`MODEL_FLAGS`). On the CLI `--data` is required
    (a caller of `train()` may pass the data set instead)."""

    data: str | None = opt(None, "training set directory (with manifest.json)", required=True)
    val: str | None = opt(None, "validation set directory (held-out town and weathers)")
    preset: str = opt("lite", "model size: lite (trains on a CPU) or paper (d 256, 6 layers, ResNet-50/18)",
                      choices=sorted(PRESETS))
    epochs: int = opt(4, "passes over the training set")
    out: str = opt("runs/lite", "run directory")
    resume: bool = opt(False, "continue from OUT/last.pt")
    force: bool = opt(False, "start a new run in an --out that holds one: the old run is moved to OUT.bak-<time> "
                             "first (without it, train refuses such an --out)")
    batch_size: int = opt(32, "per process")
    lr: float = opt(1e-3, "transformer learning rate (the backbones get backbone_lr_ratio of it)")
    backbone_lr_ratio: float = opt(0.4, "backbone learning rate / transformer learning rate (paper: 1e-4 / 2.5e-4)")
    weight_decay: float = opt(0.05, "AdamW weight decay (paper table 6)")
    grad_clip: float = opt(10.0, "max gradient norm (paper table 6)")
    max_steps: int | None = opt(None, "stop after this many optimizer steps, all epochs together "
                                      "(INTERFUSER_FAST=1 on the CLI: 5)")
    workers: int = opt(2, "DataLoader worker processes")
    seed: int = opt(0, "initialisation, data order and augmentation")
    device: str = opt("auto", "auto: cuda if available", choices=("auto", "cpu", "cuda"))
    augment: bool = opt(True, "turn off scaling and colour jitter (augment: %(default)s without the flag)",
                        flag="--no-augment")
    log_every: int = opt(25, "steps between training-loss log lines")
    val_every: int = opt(0, "also validate + checkpoint every N steps (0: at epoch ends only; resume "
                            "continues mid-epoch)")
    threads: int | None = opt(None, "torch CPU threads (None: torch's default)")
    # Speed only: the same losses on the same batch (benchmarks/model.py measures them; and why not channels-last).
    prefetch: bool = opt(True, "with --workers 0 and fewer --threads than cores, load the next batch in a "
                               "thread while this one trains (prefetch: %(default)s without the flag)",
                         flag="--no-prefetch")
    compile: bool = opt(False, "torch.compile the model: faster steps after a first step of about two minutes "
                               "(needs a C++ compiler)")
    time_budget_min: float | None = opt(None, "stop after this many minutes; the lr schedule follows the clock "
                                              "(not step-reproducible)")
    model_overrides: dict = opt({}, "ModelConfig fields (ablations)", flag="")
    # Not in the paper (defaults = the paper's recipe); see datasets/pretrained/README.md for their effect.
    balance_traffic: bool = opt(False, "weight each traffic output's positives by the training set's "
                                       "negative/positive ratio", group=RECIPE)
    turn_weight: float = opt(1.0, "draw frames whose plan turns or that lie in a junction this many times as "
                                  "often", group=RECIPE)
    map_object_power: float = opt(0.0, "weight each of the density map's positive cells by one over its object's "
                                        "cells to this power: 1 counts a pedestrian (one or two cells) as much as a "
                                        "car (about ten), 0 is the paper's loss", group=RECIPE)
    map_negative_weight: float = opt(1.0, "multiply the density map probability loss's mean over empty cells by "
                                           "this: an L1 loss marks an object wherever its chance beats the ratio of "
                                           "the cell weights, a few percent in the paper's balanced means (losses.py); "
                                           "1 is the paper's", group=RECIPE)
    night_augment: float = opt(0.0, "darken this share of the training frames, every camera view by one factor "
                                    "in [0.15, 0.5], the lit lamps kept (no training weather is as dark as the "
                                    "held-out night); 0 is the paper's", group=RECIPE)
    init_from: str | None = opt(None, "start from this checkpoint's weights (a fresh optimizer and schedule; not "
                                      "with --resume); default: random init", group=RECIPE)
    train_only: str | None = opt(None, "train only these modules of the model (comma-separated top-level names, "
                                       "e.g. waypoint_head) from --init-from's weights: the rest keeps them exactly, "
                                       "its BatchNorm statistics and dropout in eval mode; default: the whole model",
                                 group=RECIPE)

    def __post_init__(self) -> None:
        check_numbers(self)


# Numeric fields and the values they allow (a NaN or an infinity never): refused when the config is made,
# before any file is written. (field, lowest, the lowest itself allowed, highest or None).
LIMITS = (("epochs", 1, True, None), ("batch_size", 1, True, None), ("max_steps", 1, True, None),
          ("workers", 0, True, None), ("log_every", 1, True, None), ("val_every", 0, True, None),
          ("threads", 1, True, None), ("lr", 0, False, None), ("backbone_lr_ratio", 0, True, None),
          ("weight_decay", 0, True, None), ("grad_clip", 0, False, None), ("time_budget_min", 0, False, None),
          ("turn_weight", 0, False, None), ("map_object_power", 0, True, None),
          ("map_negative_weight", 0, True, None), ("night_augment", 0, True, 1))


def check_numbers(cfg: TrainConfig) -> None:
    """Raise ValueError naming the flag when a numeric option is NaN, infinite or out of its range (LIMITS)."""
    values = [(f"--{name.replace('_', '-')}", getattr(cfg, name), low, low_ok, high)
              for name, low, low_ok, high in LIMITS]
    values.append(("--goal-lookahead-m", cfg.model_overrides.get("goal_lookahead_m"), 0, True, None))
    for flag, value, low, low_ok, high in values:
        if value is None:
            continue
        finite = math.isfinite(value)
        if not (finite and (value >= low if low_ok else value > low) and (high is None or value <= high)):
            span = f"between {low} and {high}" if high is not None else f"{'at least' if low_ok else 'more than'} {low}"
            raise ValueError(f"{flag} {value:g}: must be {'a finite number, ' if not finite else ''}{span}")


# CLI flags that fill TrainConfig.model_overrides: (group, flag, add_argument keywords, value -> overrides).
MODEL_FLAGS = (
    (ABLATIONS, "--sensors", dict(default=None, choices=sorted(SENSOR_SUBSETS), help="sensor subset"),
     lambda v: {"sensors": SENSOR_SUBSETS[v]} if v else {}),
    (ABLATIONS, "--no-sensor-embedding", dict(action="store_true", help="drop the learned sensor embedding"),
     lambda v: {"use_sensor_embedding": False} if v else {}),
    (ABLATIONS, "--no-position-encoding", dict(action="store_true", help="drop the 2D sine position encoding"),
     lambda v: {"use_position_encoding": False} if v else {}),
    (ABLATIONS, "--concat-views", dict(action="store_true", help="the three RGB views stacked as one image"),
     lambda v: {"concat_views": True} if v else {}),
    (ABLATIONS, "--view-mask", dict(action="store_true", help="no attention between views (block-diagonal mask)"),
     lambda v: {"view_mask": True} if v else {}),
    (RECIPE, "--goal-lookahead-m", dict(type=float, default=None, help=(
        "the goal input is the first goal point at least this far away (default: the preset's, 0: the next "
        "goal, as in the paper); the data must be generated with the same value")),
     lambda v: {"goal_lookahead_m": v} if v is not None else {}),
    (RECIPE, "--goal-points", dict(type=int, default=None, choices=(1, 2), help=(
        "goal points the waypoint GRU embeds: 1, the target (the paper), or 2, also the goal after it, which "
        "shows where a junction leads before the car reaches it (default: the preset's)")),
     lambda v: {"goal_points": v} if v is not None else {}),
)


# ----------------------------------------------------------------------------- optimisation
def parameter_groups(model: InterFuserLite, lr: float, backbone_lr_ratio: float, weight_decay: float) -> list[dict]:
    """AdamW groups: backbone vs transformer learning rate, x decay vs no decay.

    Weight decay applies to weight matrices and kernels (dim >= 2) but not to biases,
    norm parameters and the 1-D embeddings (the usual AdamW practice, as in nanoGPT).
    """
    groups: dict[tuple[bool, bool], list] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        backbone = name.startswith(("camera_backbone.", "lidar_backbone."))
        decay = p.dim() >= 2 and "embedding" not in name and "query_position" not in name
        groups.setdefault((backbone, decay), []).append(p)
    out = []
    for (backbone, decay), params in sorted(groups.items()):
        base = lr * (backbone_lr_ratio if backbone else 1.0)
        out.append({"params": params, "lr": base, "base_lr": base,
                    "weight_decay": weight_decay if decay else 0.0,
                    "name": ("backbone" if backbone else "transformer") + ("" if decay else "_no_decay")})
    return out


def lr_factor(step: float, total_steps: int, warmup_steps: int) -> float:
    """Learning-rate multiplier at optimizer step `step` (0-based): linear warm-up, then cosine
    down to MIN_LR_FRACTION at `total_steps`. The run's one schedule: a time-budget run asks it
    at the step its clock has reached, `schedule_progress(...) * total_steps` (a float)."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return MIN_LR_FRACTION + (1 - MIN_LR_FRACTION) * 0.5 * (1 + math.cos(math.pi * progress))


def schedule_progress(step: int, total_steps: int, elapsed_s: float, budget_s: float | None) -> float:
    """Fraction of the run done: by steps, or by wall time when a budget is set (whichever is further).

    With a time budget the learning rate follows the clock, so the cosine ends on time
    whatever the machine's load - at the price of step-exact reproducibility.
    """
    progress = step / total_steps
    if budget_s:
        progress = max(progress, elapsed_s / budget_s)
    return min(progress, 1.0)


def train_step(model: nn.Module, batch: dict, optimizer: torch.optim.Optimizer, grad_clip: float,
               traffic_pos_weight: torch.Tensor | None = None, object_power: float = 0.0,
               negative_weight: float = 1.0) -> dict[str, float]:
    """One optimizer step on one batch (already on the device). Returns the loss parts and grad norm."""
    pred = model({k: batch[k] for k in INPUT_KEYS if k in batch})
    loss, parts = total_loss(pred, {k: batch[k] for k in TARGET_KEYS}, traffic_pos_weight, object_power,
                              negative_weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    parts["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip))
    # Checked after backward, not before: under DDP the all-reduce spreads one rank's NaN to every
    # rank's gradient norm, so all ranks stop together. The step is not taken: the weights stay good.
    if not (math.isfinite(parts["total"]) and math.isfinite(parts["grad_norm"])):
        raise NonFiniteLoss(f"the training loss is {parts['total']:.4g} (gradient norm {parts['grad_norm']:.4g})")
    optimizer.step()
    return parts


# ----------------------------------------------------------------------------- inputs
def model_config_for(cfg: TrainConfig) -> ModelConfig:
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[cfg.preset].replace(**cfg.model_overrides)


def open_dataset(root: str, augment: bool, seed: int = 0, night: float = 0.0):
    """MinitownDataset(root, augment=...) - imported here so the trainer imports without data/."""
    if not Path(root, "manifest.json").exists():
        raise FileNotFoundError(
            f"no data set at {root} (missing {root}/manifest.json); generate one with "
            "`make data` or `python -m interfuser_lite generate ...`"
        )
    from interfuser_lite.data import MinitownDataset

    return MinitownDataset(root, augment=augment, seed=seed, night=night)


def check_goal_rule(name: str, dataset, mcfg: ModelConfig) -> None:
    """Refuse a data set whose goal labels follow another rule than the model's goal input."""
    config = getattr(dataset, "manifest", {}).get("config") if dataset is not None else None
    if config is None:
        return   # not a MinitownDataset (a test's in-memory set): nothing recorded to compare
    have = float(config.get("goal_lookahead_m", 0.0))
    if have != mcfg.goal_lookahead_m:
        raise ValueError(f"{name}: the data set's goal labels skip goals nearer than {have:g} m, the model's goal "
                         f"input {mcfg.goal_lookahead_m:g} m; generate it with --goal-lookahead-m "
                         f"{mcfg.goal_lookahead_m:g} or train with --goal-lookahead-m {have:g}")


# ----------------------------------------------------------------------------- the loop
def train(cfg: TrainConfig, train_set=None, val_set=None) -> dict:
    """Run (or resume) a training run. Datasets default to MinitownDataset(cfg.data / cfg.val).

    Validation and checkpoints happen at the end of every epoch and, with val_every > 0,
    every val_every steps. Returns {"best": best validation entry (or the last one without
    a validation set), "last": the last entry, "out": run dir, "steps": optimizer steps}.
    """
    rank, world, local_rank, device = setup_distributed(cfg.device)
    try:
        seed_everything(cfg)
        out = Path(cfg.out)
        with contextlib.ExitStack() as stack:
            try:   # rank 0 claims the run folder (run_folder.py), then checks every input set, before any step
                backup = stack.enter_context(claim_run_folder(out, cfg.resume, cfg.force)) if rank == 0 else None
                train_set, val_set, mcfg = open_inputs(cfg, train_set, val_set, world, verify=rank == 0)
            except BaseException:
                all_agree(False, world, device)   # the other ranks stop too, instead of waiting for rank 0
                raise
            if not all_agree(True, world, device):
                raise ValueError("another process of this torchrun could not start; its message says why")
            return run_training(cfg, train_set, val_set, mcfg, out, backup, rank, world, local_rank, device)
    finally:
        if is_distributed():
            import torch.distributed as dist

            dist.destroy_process_group()


def run_training(cfg: TrainConfig, train_set, val_set, mcfg: ModelConfig, out: Path, backup: Path | None,
                 rank: int, world: int, local_rank: int, device: torch.device) -> dict:
    """The run itself, once its folder is held and its inputs checked (`train`'s result)."""
    model = InterFuserLite(mcfg).to(device)
    freeze_all_but(model, cfg)   # before the optimizer: its groups hold the trained parameters only
    optimizer = torch.optim.AdamW(parameter_groups(model, cfg.lr, cfg.backbone_lr_ratio, cfg.weight_decay))
    state = TrainState(cfg, model, optimizer)
    if cfg.resume:
        state.load(out / "last.pt", device)
    elif cfg.init_from:
        init_weights(model, cfg, device)
    run = start_run(cfg, state, train_set, val_set, out, rank, world, local_rank, device)
    if backup is not None:
        log(out, f"--force: the run that was in {out} is now in {backup}")
    last_entry = None
    with stop_on_interrupt(run.stop, enabled=world == 1):
        try:
            while state.epoch < cfg.epochs and state.step < run.total_steps and not run.out_of_time():
                run_epoch(state, run)
                if run.stop.requested and state.step < run.total_steps:
                    raise stopped(state, run)
                last_entry = validate_and_checkpoint(state, run)
        except NonFiniteLoss as err:
            raise non_finite(err, state, run) from None
    if run.main_process:
        log(out, f"done: {state.step} steps in {time.time() - run.t_start:.0f} s; best at step "
                 f"{state.best['step'] if state.best else None}; run directory {out}")
    return {"best": state.best, "last": last_entry, "out": str(out), "steps": state.step}


def seed_everything(cfg: TrainConfig) -> None:
    """Threads, then Python's, NumPy's and torch's RNG from cfg.seed."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)


def open_inputs(cfg: TrainConfig, train_set, val_set, world: int, verify: bool = True):
    """(train_set, val_set or None, ModelConfig), checked: the goal rule, at least one batch and, with
    `verify`, every shard of both sets against its manifest (`verify_shards`)."""
    if train_set is None:
        if cfg.data is None:
            raise ValueError("no training data: pass --data DIR")
        train_set = open_dataset(cfg.data, augment=cfg.augment, seed=cfg.seed, night=cfg.night_augment)
    if val_set is None and cfg.val is not None:
        val_set = open_dataset(cfg.val, augment=False)
    mcfg = model_config_for(cfg)
    for name, ds in (("--data", train_set), ("--val", val_set)):
        check_goal_rule(name, ds, mcfg)
    if len(train_set) < cfg.batch_size * world:
        raise ValueError(f"training set has {len(train_set)} frames, fewer than one batch "
                         f"({cfg.batch_size} x {world} processes); lower --batch-size")
    if verify:
        for name, ds in (("--data", train_set), ("--val", val_set)):
            verify_shards(name, ds)
    return train_set, val_set, mcfg


def init_weights(model: InterFuserLite, cfg: TrainConfig, device: torch.device) -> None:
    """--init-from: the checkpoint's weights; its config may differ from the run's only in the goal input
    (goal_lookahead_m, and goal_points 1 -> 2: the goal embedding gains zero columns for the goal after
    the target, so the run starts from the checkpoint's outputs exactly)."""
    init = load_pretrained(cfg.init_from, map_location=str(device))
    # the goal rule changes what the goal input means, not a weight: fine-tuning may change it
    goal_input = dict(goal_lookahead_m=model.cfg.goal_lookahead_m, goal_points=model.cfg.goal_points)
    if init.cfg.replace(**goal_input) != model.cfg or init.cfg.goal_points > model.cfg.goal_points:
        raise ValueError(f"--init-from: {cfg.init_from} has another model config than --preset "
                         f"{cfg.preset} with these ablation flags (or more goal points: {init.cfg.goal_points}); "
                         "use a matching checkpoint")
    state = init.state_dict()
    key = "waypoint_head.goal_embedding.weight"
    extra = model.state_dict()[key].shape[1] - state[key].shape[1]
    if extra:   # goal_points 1 -> 2
        state[key] = torch.cat([state[key], state[key].new_zeros(state[key].shape[0], extra)], dim=1)
    model.load_state_dict(state)


def trained_modules(model: InterFuserLite, cfg: TrainConfig) -> list[str] | None:
    """The top-level modules --train-only names (None: the whole model trains), checked against the model's."""
    if not cfg.train_only:
        return None
    names = [n.strip() for n in cfg.train_only.split(",") if n.strip()]
    known = [n for n, _ in model.named_children()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ValueError(f"--train-only {cfg.train_only!r}: {unknown or 'no module'} is not a module of the model; "
                         f"name some of {known}")
    if not (cfg.init_from or cfg.resume):
        raise ValueError("--train-only trains part of a model and keeps the rest as it is: start it from a "
                         "trained checkpoint with --init-from")
    return names


def freeze_all_but(model: InterFuserLite, cfg: TrainConfig) -> None:
    """--train-only: every parameter outside the named modules stops requiring gradients (so no optimizer
    group holds it and no backward pass reaches it)."""
    names = trained_modules(model, cfg)
    if names is not None:
        for name, p in model.named_parameters():
            p.requires_grad_(name.split(".", 1)[0] in names)


def keep_frozen_in_eval(model: nn.Module) -> None:
    """After model.train(): the modules --train-only froze (parameters, none requiring grad) back in eval
    mode, so their BatchNorm running statistics stay the checkpoint's and no dropout perturbs the
    features the trained part reads. Derived from the parameters, so a resumed run needs no flag parsing."""
    for module in model.children():
        params = list(module.parameters())
        if params and not any(p.requires_grad for p in params):
            module.eval()


def start_run(cfg: TrainConfig, state: TrainState, train_set, val_set, out: Path, rank: int, world: int,
              local_rank: int, device: torch.device) -> Run:
    """Wrap the model for DDP, build the sampler and loaders, fix the step counts; rank 0 writes
    config.json and the first log line."""
    from torch.utils.data import DataLoader

    model = state.model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        model = DDP(model, device_ids=[local_rank] if device.type == "cuda" else None)
    if cfg.compile:   # the steps only: validation and checkpoints use the plain module (state.model)
        model = torch.compile(model)
    pos_weight, weights = recipe_weights(cfg, train_set, device, out if rank == 0 else None)
    sampler = EpochSampler(len(train_set), cfg.batch_size, cfg.seed, rank, world, weights)
    pin = device.type == "cuda"
    loader = DataLoader(train_set, batch_size=cfg.batch_size, sampler=sampler, drop_last=True,
                        num_workers=cfg.workers, pin_memory=pin, persistent_workers=False)
    val_loader = None
    if val_set is not None and rank == 0:
        val_loader = DataLoader(val_set, batch_size=cfg.batch_size, shuffle=False,
                                num_workers=cfg.workers, pin_memory=pin)
    total_steps = cfg.epochs * sampler.batches_per_epoch
    if cfg.max_steps is not None:
        total_steps = min(total_steps, cfg.max_steps)
    warmup_steps = max(1, int(WARMUP_FRACTION * total_steps))
    prefetch = cfg.prefetch and cfg.workers == 0 and prefetch_helps(torch.get_num_threads())
    run = Run(cfg, out, device, rank, world, model, sampler, loader, val_loader, total_steps, warmup_steps,
              pos_weight, prefetch)
    if run.main_process:
        n_params = sum(p.numel() for p in state.model.parameters())
        n_trained = count_parameters(state.model)   # fewer with --train-only
        atomic.write_text(out / "config.json", json.dumps(
            {"train": asdict(cfg), "model": state.model.cfg.to_dict(), "parameters": n_params,
             "trained_parameters": n_trained,
             "world_size": world, "device": str(device), "threads": torch.get_num_threads()}, indent=2))
        log(out, f"{'resume at step ' + str(state.step) if cfg.resume else 'start'}: preset {cfg.preset}, "
                 f"{n_params:,} parameters{f' ({n_trained:,} trained)' if n_trained < n_params else ''}, "
                 f"{len(train_set)} training frames, "
                 f"{run.steps_per_epoch} steps/epoch x {cfg.epochs} epochs -> {total_steps} steps "
                 + (f"(warm-up {warmup_steps}), " if not cfg.time_budget_min else
                    f"or {cfg.time_budget_min:g} min, whichever ends first (the schedule follows the "
                    f"clock: warm-up over the first {WARMUP_FRACTION:.0%}), ")
                 + f"{world} process(es) on {device}, {torch.get_num_threads()} threads"
                 + (", the next batch loading in a thread" if prefetch else ""))
    run.t_start = time.time() - (state.history["train"][-1]["time_s"] if state.history["train"] else 0.0)
    return run


def recipe_weights(cfg: TrainConfig, train_set, device: torch.device, log_to: Path | None):
    """(traffic BCE pos_weight (3,) or None, per-frame sampling weights (N,) or None): the
    switches not in the paper, from the training labels; logged to `log_to` when given."""
    pos_weight, weights = None, None
    if cfg.balance_traffic or cfg.turn_weight != 1.0:
        lab = label_arrays(train_set, ("waypoints", "traffic"))
        if cfg.balance_traffic:
            pos_weight = traffic_pos_weight(lab["traffic"]).to(device)
        if cfg.turn_weight != 1.0:
            weights = turn_weights(lab["waypoints"], lab["traffic"], cfg.turn_weight)
    said = []
    if pos_weight is not None:
        said.append(f"traffic BCE pos_weight {[round(float(w), 1) for w in pos_weight]}")
    if weights is not None:
        said.append(f"turning/junction frames x{cfg.turn_weight:g} ({(weights > 1).mean():.1%} of the frames)")
    if cfg.map_object_power:
        said.append(f"density map positives weighted by (object cells)^-{cfg.map_object_power:g}")
    if cfg.map_negative_weight != 1.0:
        said.append(f"density map probability loss over empty cells x{cfg.map_negative_weight:g}")
    if cfg.night_augment:
        said.append(f"{cfg.night_augment:.0%} of the frames darkened to a night, lit lamps kept")
    mcfg = model_config_for(cfg)
    if mcfg.goal_lookahead_m:
        said.append(f"the goal is the first goal point at least {mcfg.goal_lookahead_m:g} m away")
    if mcfg.goal_points == 2:
        said.append("the waypoint GRU also reads the goal after the target")
    if cfg.train_only:
        said.append(f"only {cfg.train_only} trained, the rest frozen at --init-from's weights")
    if log_to is not None and said:
        log(log_to, "not in the paper: " + "; ".join(said))
    return pos_weight, weights


def run_epoch(state: TrainState, run: Run) -> None:
    """The rest of the current epoch (all of it, unless resumed mid-epoch): optimizer steps, training
    log rows, and with val_every the mid-epoch validations. Stops early at total_steps or out of time."""
    from tqdm.auto import tqdm

    cfg = run.cfg
    run.sampler.set_epoch(state.epoch, skip_batches=state.batches_done)
    if hasattr(run.loader.dataset, "set_epoch"):  # MinitownDataset seeds augmentation by (seed, epoch, index)
        run.loader.dataset.set_epoch(state.epoch)
    run.model.train()
    keep_frozen_in_eval(state.model)   # the raw model's children, not the DDP wrapper's
    acc: dict[str, float] = {}
    n_acc = 0
    batches = prefetched(run.loader) if run.prefetch else run.loader
    bar = tqdm(batches, desc=f"epoch {state.epoch + 1}/{cfg.epochs}", disable=not run.main_process,
               initial=state.batches_done, total=run.steps_per_epoch, mininterval=5.0, dynamic_ncols=True)
    for batch in bar:
        at = state.step if run.budget_s is None else (   # a time budget: the clock's share of the run, as a step
            schedule_progress(state.step, run.total_steps, time.time() - run.t_start, run.budget_s) * run.total_steps)
        factor = lr_factor(at, run.total_steps, run.warmup_steps)
        for g in state.optimizer.param_groups:
            g["lr"] = g["base_lr"] * factor
        parts = train_step(run.model, to_device(batch, run.device), state.optimizer, cfg.grad_clip, run.pos_weight,
                           cfg.map_object_power, cfg.map_negative_weight)
        state.step += 1
        state.batches_done += 1
        for k, v in parts.items():
            acc[k] = acc.get(k, 0.0) + v
        n_acc += 1
        if state.step % cfg.log_every == 0 or state.step == run.total_steps:
            row = {k: v / n_acc for k, v in acc.items()}
            row.update(step=state.step, epoch=state.epoch + state.batches_done / run.steps_per_epoch,
                       lr=state.optimizer.param_groups[-1]["lr"], time_s=time.time() - run.t_start)
            state.history["train"].append(row)
            bar.set_postfix(loss=f"{row['total']:.3f}", pt=f"{row['pt']:.3f}", map=f"{row['map']:.3f}")
            acc, n_acc = {}, 0
        if (state.step >= run.total_steps or state.batches_done == run.steps_per_epoch or run.out_of_time()
                or run.stop.requested):
            break
        if cfg.val_every and state.step % cfg.val_every == 0:
            validate_and_checkpoint(state, run, plot=state.step % (4 * cfg.val_every) == 0)
            run.model.train()
            keep_frozen_in_eval(state.model)
    bar.close()
    if state.batches_done == run.steps_per_epoch:
        state.epoch, state.batches_done = state.epoch + 1, 0


def validate_and_checkpoint(state: TrainState, run: Run, plot: bool = True) -> dict:
    """Rank 0: validate, save last (and best, model.pt), metrics.json, curves; all ranks meet after."""
    entry = {"epoch": round(state.epoch + state.batches_done / run.steps_per_epoch, 4), "step": state.step,
             "time_s": round(time.time() - run.t_start, 1)}
    if run.main_process:
        if run.val_loader is not None:
            entry.update(evaluate(state.model, run.val_loader, run.device))
            state.history["val"].append(entry)
        improved = run.val_loader is None or state.best is None or entry["total"] < state.best["total"]
        if improved:
            state.best = entry
        state.save(run.out / "last.pt", *([run.out / "best.pt"] if improved else []))
        if improved:
            state.save_weights(run.out / "model.pt", entry)
        atomic.write_text(run.out / "metrics.json", json.dumps(state.history["val"] or [entry], indent=2))
        if plot and state.history["train"]:
            from interfuser_lite.viz import plot_training_curves  # matplotlib only when drawing

            plot_training_curves(state.history, run.out / "curves.png")
        log(run.out, "validation " + " ".join(f"{k}={fmt_value(v)}" for k, v in entry.items()))
    if run.world > 1:
        import torch.distributed as dist

        dist.barrier()
    return entry


# ----------------------------------------------------------------------------- CLI
class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and every option's default."""


def add_commands(subparsers) -> None:
    """Register `train` on the package CLI: one option per TrainConfig field (its metadata) and MODEL_FLAGS."""
    p = subparsers.add_parser("train", help="train InterFuserLite (CPU, GPU or torchrun)",
                              description=__doc__, formatter_class=_HelpFormatter)
    groups = {None: p, RECIPE: p.add_argument_group(RECIPE), ABLATIONS: p.add_argument_group(ABLATIONS)}
    add_options(TrainConfig, groups)
    for group, flag, kw, _to_overrides in MODEL_FLAGS:
        groups[group].add_argument(flag, **kw)
    p.set_defaults(func=_run_cli)
    v = subparsers.add_parser("validate", help="a checkpoint's validation metrics on a data set (as training "
                              "logs them)", description=VALIDATE_HELP, formatter_class=_HelpFormatter)
    v.add_argument("--checkpoint", default=None, help="checkpoint file (None: the committed pretrained file)")
    v.add_argument("--data", default="datasets/minitown-val", help="labelled data set (manifest.json inside)")
    v.add_argument("--batch-size", type=int, default=50, help="frames per forward pass")
    v.add_argument("--threads", type=int, default=None, help="torch CPU threads (None: torch's default)")
    v.add_argument("--out", default=None, help="also write the metrics to this JSON file")
    v.set_defaults(func=_run_validate)


VALIDATE_HELP = """\
A checkpoint's validation metrics on a labelled data set, the numbers training writes to
metrics.json: the loss terms, waypoint L1 [m], detection precision, recall and F1 (per object
kind too), and the traffic-state accuracies (red light, stop sign, junction). Prints them as
JSON; --out also writes them to a file (its folder must exist: it is checked before the work).

examples:
  python -m interfuser_lite validate                      # the committed checkpoint on make data's set
  python -m interfuser_lite validate --checkpoint runs/lite/model.pt --data datasets/minitown-val
  python -m interfuser_lite validate --data datasets/sample --out runs/sample-metrics.json
"""


def validate_checkpoint(checkpoint: str | None, data: str, batch_size: int = 50) -> dict[str, float]:
    """`val_metrics.evaluate` of a checkpoint (None: the pretrained file) on a data set, on the CPU."""
    model = load_pretrained(None if checkpoint is None else Path(checkpoint))
    dataset = open_dataset(data, augment=False)
    check_goal_rule(data, dataset, model.cfg)
    verify_shards("--data", dataset)
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    return evaluate(model, loader, torch.device("cpu"))


def _run_validate(args: argparse.Namespace) -> int:
    if args.batch_size < 1 or (args.threads is not None and args.threads < 1):
        raise ValueError(f"--batch-size {args.batch_size} and --threads {args.threads}: both must be at least 1")
    if args.out:   # before the work, not after it: a missing folder would lose the whole validation
        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out {out} is a folder; name a file, e.g. {out / 'metrics.json'}")
        if not out.parent.is_dir():
            raise FileNotFoundError(f"--out {out}: no folder {out.parent}; create it (mkdir -p {out.parent}) "
                                    "or choose another --out")
    if args.threads:
        torch.set_num_threads(args.threads)
    metrics = validate_checkpoint(args.checkpoint, args.data, args.batch_size)
    text = json.dumps(metrics, indent=1)
    if args.out:
        atomic.write_text(Path(args.out), text + "\n")
    print(text)
    return 0


def _run_cli(args: argparse.Namespace) -> int:
    values = cli_values(args, TrainConfig)
    overrides: dict = {}
    for _group, flag, _kw, to_overrides in MODEL_FLAGS:
        overrides.update(to_overrides(getattr(args, flag[2:].replace("-", "_"))))
    if fast_mode() and values["max_steps"] is None:
        values["max_steps"] = 5  # CI: a smoke run
    try:
        result = train(TrainConfig(**values, model_overrides=overrides))
    except TrainingStopped as stop:
        print(stop, file=sys.stderr)
        return 130   # the shell's code for a command ended by Ctrl-C (128 + SIGINT)
    except KeyboardInterrupt:   # a second Ctrl-C, or one before the first step
        out = Path(values["out"])
        held = f"{out} holds {run_step(out)}" if (out / "last.pt").is_file() else "no checkpoint was written"
        print(f"interrupted; {held}", file=sys.stderr)
        return 130
    if result["best"] is not None and int(os.environ.get("RANK", 0)) == 0:
        keys = ("waypoint_l1_m", "detection_f1", "light_accuracy", "stop_accuracy", "junction_accuracy")
        print(json.dumps({k: result["best"][k] for k in keys if k in result["best"]}))
    return 0


if __name__ == "__main__":
    from interfuser_lite.__main__ import main

    sys.exit(main(["train", *sys.argv[1:]]))
