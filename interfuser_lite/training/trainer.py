"""The trainer: `python -m interfuser_lite train ...` on a CPU, one GPU, or many with torchrun.

    python -m interfuser_lite train --data datasets/minitown --val datasets/minitown-val \
        --preset lite --epochs 4 --out runs/lite
    torchrun --nproc_per_node 2 -m interfuser_lite train ...     # same code, DDP

Recipe (paper appendix C, table 6): AdamW with weight decay 0.05, two
learning rates - the CNN backbones at 0.4x the transformer's (paper: 1e-4 vs 2.5e-4) -
a linear warm-up over the first 5/35 of the steps then a cosine decay, gradient clipping
at norm 10, the paper's loss weights (`training.losses`), augmentation (random scaling 0.9-1.1,
colour jitter) done by the data set. Everything is seeded: the same seed gives the same
metrics on the same machine; `--resume` continues from `last.pt` at an epoch boundary.

Distributed: DistributedDataParallel only when launched by torchrun (env RANK and
WORLD_SIZE set); gloo on CPU, nccl on GPU. A plain `python -m` run never touches the
process group (the reference calls it unconditionally and crashes on one GPU;
`training.distributed`).

The loop, top to bottom: `train` seeds, opens and checks the inputs (`open_inputs`), builds
the model and a `TrainState` (`training.state`: what the loop changes, saved and loaded for
--resume), fixes the `Run` (`start_run`: DDP, sampler and loaders from `training.sampling`,
step counts), then alternates `run_epoch` and `validate_and_checkpoint` until the epochs,
the steps or the --stop-after-min limit run out. The CLI (`training.cli`) is built from
`TrainConfig`'s fields (`training.config`); the optimizer, its schedule and one step are
`training.recipe`; --init-from, --init-partial and --train-only are `training.fine_tune`.

A run directory holds: `last.pt`, `best.pt` (lowest validation loss; full checkpoints;
`--resume` continues from last.pt, mid-epoch too, with the same data order), `model.pt`
(the best weights and config only, what `load_checkpoint` reads), `metrics.json` (one
entry per validation), `log.txt`, `curves.png`, `config.json`. `train` holds it for the whole run
(`training.run_folder`: the folder lock; a run there is never replaced without --resume or --force) and
checks every shard of both sets before the first step. Ctrl-C ends the step in progress, saves
it to last.pt and exits 130; a NaN or infinite loss stops the run before its step is taken.

Validation metrics: `interfuser_lite.training.validation` (the waypoint, detection and traffic numbers
in metrics.json).
"""
from __future__ import annotations

import contextlib
import json
import random
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from interfuser_lite import atomic
from interfuser_lite.model import InterFuserLite, ModelConfig, count_parameters
from interfuser_lite.training.config import TrainConfig, model_config_for
from interfuser_lite.training.distributed import all_agree, is_distributed, setup_distributed
from interfuser_lite.training.fine_tune import freeze_all_but, init_partial, init_weights, keep_frozen_in_eval
from interfuser_lite.training.recipe import (
    WARMUP_FRACTION,
    lr_factor,
    parameter_groups,
    schedule_progress,
    train_step,
)
from interfuser_lite.training.run_folder import claim_run_folder, verify_shards
from interfuser_lite.training.sampling import (
    EpochSampler,
    label_arrays,
    prefetch_helps,
    prefetched,
    traffic_pos_weight,
    turn_weights,
)
from interfuser_lite.training.state import (
    NonFiniteLoss,
    Run,
    TrainState,
    fmt_value,
    log,
    non_finite,
    stop_on_interrupt,
    stopped,
)
from interfuser_lite.training.validation import to_device, validation_metrics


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
    partial = init_partial(model, cfg.init_partial, str(device)) if cfg.init_partial and not cfg.resume else None
    run = start_run(cfg, state, train_set, val_set, out, rank, world, local_rank, device)
    if partial is not None and run.main_process:
        log(out, f"--init-partial {cfg.init_partial}: {partial.line()}")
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
                 + (f"(warm-up {warmup_steps}), " if not cfg.stop_after_min else
                    f"or {cfg.stop_after_min:g} min, whichever ends first (the schedule follows the "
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
        at = state.step if run.stop_after_s is None else (   # --stop-after-min: the clock's share of the run, as a step
            schedule_progress(state.step, run.total_steps, time.time() - run.t_start, run.stop_after_s)
            * run.total_steps)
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
            entry.update(validation_metrics(state.model, run.val_loader, run.device))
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

