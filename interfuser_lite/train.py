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
process group (the reference calls it unconditionally and crashes on one GPU).

A run directory holds: `last.pt`, `best.pt` (lowest validation loss; full checkpoints;
`--resume` continues from last.pt, mid-epoch too, with the same data order), `model.pt`
(the best weights and config only, what `load_pretrained` reads), `metrics.json` (one
entry per validation), `log.txt`, `curves.png`, `config.json`.

Validation metrics: `interfuser_lite.val_metrics` (the waypoint, detection and traffic numbers
in metrics.json).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from interfuser_lite import atomic, fast_mode
from interfuser_lite.losses import TARGET_KEYS, total_loss
from interfuser_lite.model import INPUT_KEYS, PRESETS, SENSOR_SUBSETS, InterFuserLite, ModelConfig, count_parameters
from interfuser_lite.model.checkpoint import CHECKPOINT_FORMAT, load_pretrained, read_checkpoint
from interfuser_lite.val_metrics import evaluate, to_device

WARMUP_FRACTION = 5 / 35  # paper: 5 warm-up epochs of 35
MIN_LR_FRACTION = 0.01  # the cosine decays to 1% of the initial learning rate


@dataclass
class TrainConfig:
    """Arguments of a training run (the CLI flags, one to one)."""

    data: str | None = None  # training set root (a MinitownDataset directory)
    val: str | None = None  # validation set root (held-out town and weathers)
    preset: str = "lite"  # ModelConfig preset, see model.PRESETS
    epochs: int = 4  # passes over the training set
    out: str = "runs/lite"  # run directory
    resume: bool = False  # continue from out/last.pt
    batch_size: int = 32  # per process
    lr: float = 1e-3  # transformer learning rate (the backbones get backbone_lr_ratio of it)
    backbone_lr_ratio: float = 0.4  # paper: 1e-4 / 2.5e-4
    weight_decay: float = 0.05  # paper table 6
    grad_clip: float = 10.0  # max gradient norm, paper table 6
    max_steps: int | None = None  # stop after this many optimizer steps (all epochs together)
    workers: int = 2  # DataLoader worker processes
    seed: int = 0
    device: str = "auto"  # "auto" (cuda if available), "cpu", "cuda"
    augment: bool = True  # random scaling and colour jitter in the training set
    log_every: int = 25  # steps between training-loss log points
    val_every: int = 0  # also validate and checkpoint every this many steps (0: at epoch ends only)
    threads: int | None = None  # torch CPU threads (None: torch's default)
    time_budget_min: float | None = None  # end by this wall time: the schedule follows elapsed time
    model_overrides: dict = field(default_factory=dict)  # ModelConfig fields (ablations)
    # Not in the paper (defaults = the paper's recipe); see datasets/pretrained/README.md for their effect.
    balance_traffic: bool = False  # BCE positives weighted by the training set's negative/positive ratio
    turn_weight: float = 1.0  # frames whose plan turns or that lie in a junction are drawn this many times as often
    init_from: str | None = None  # start from this checkpoint's weights (new optimizer and schedule; not with resume)


# ----------------------------------------------------------------------------- distributed
def setup_distributed(device_pref: str = "auto") -> tuple[int, int, int, torch.device]:
    """(rank, world_size, local_rank, device). Initialises a process group only under torchrun."""
    use_cuda = torch.cuda.is_available() and device_pref != "cpu"
    if device_pref == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda but no CUDA device is visible; use --device cpu")
    distributed = int(os.environ.get("RANK", -1)) != -1 and int(os.environ.get("WORLD_SIZE", 1)) > 1
    if not distributed:
        return 0, 1, 0, torch.device("cuda" if use_cuda else "cpu")
    import torch.distributed as dist

    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    if use_cuda:
        torch.cuda.set_device(local_rank)
        device = torch.device("cuda", local_rank)
    else:
        device = torch.device("cpu")
        # share the machine's cores instead of every process grabbing all of them
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", world))))
    dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    return rank, world, local_rank, device


def is_distributed() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized()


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
               traffic_pos_weight: torch.Tensor | None = None) -> dict[str, float]:
    """One optimizer step on one batch (already on the device). Returns the loss parts and grad norm."""
    pred = model({k: batch[k] for k in INPUT_KEYS if k in batch})
    loss, parts = total_loss(pred, {k: batch[k] for k in TARGET_KEYS}, traffic_pos_weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    parts["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip))
    optimizer.step()
    return parts


# ----------------------------------------------------------------------------- files
def plot_curves(history: dict, path: Path) -> None:
    """Training loss per log interval, validation loss and metrics per epoch -> PNG."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    steps = [r["step"] for r in history["train"]]
    ax = axes[0]
    for key, label in (("total", "total"), ("pt", "L_pt"), ("map", "L_map"), ("tf", "L_tf")):
        ax.plot(steps, [r[key] for r in history["train"]], label=f"train {label}")
    val = history["val"]
    if val:
        ax.plot([r["step"] for r in val], [r["total"] for r in val], "ko-", label="val total")
    ax.set_yscale("log")
    ax.set_xlabel("optimizer step")
    ax.set_title("loss (paper weights: 0.4 L_pt + 0.4 L_map + L_tf)")
    ax.legend(fontsize=8)
    if val:
        ep = [r["epoch"] for r in val]
        axes[1].plot(ep, [r["waypoint_l1_m"] for r in val], "o-", label="waypoint L1 [m]")
        axes[1].plot(ep, [r["waypoint_ade_m"] for r in val], "s-", label="waypoint L2 (ADE) [m]")
        axes[1].axhline(0.5, color="grey", ls="--", lw=1)
        axes[1].set_xlabel("epoch")
        axes[1].set_title("validation waypoint error")
        axes[1].legend(fontsize=8)
        for key in ("detection_f1", "detection_f1_merged", "detection_precision", "detection_recall",
                    "light_accuracy", "stop_accuracy", "junction_accuracy"):
            axes[2].plot(ep, [r[key] for r in val], "o-", label=key)
        axes[2].set_ylim(0, 1.02)
        axes[2].set_xlabel("epoch")
        axes[2].set_title("validation detection and traffic")
        axes[2].legend(fontsize=8)
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.13, top=0.9, wspace=0.25)  # (tight_layout is slow)
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


# ----------------------------------------------------------------------------- the loop
def model_config_for(cfg: TrainConfig) -> ModelConfig:
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[cfg.preset].replace(**cfg.model_overrides)


def open_dataset(root: str, augment: bool, seed: int = 0):
    """MinitownDataset(root, augment=...) - imported here so the trainer imports without data.py."""
    if not Path(root, "manifest.json").exists():
        raise FileNotFoundError(
            f"no data set at {root} (missing {root}/manifest.json); generate one with "
            "`make data` or `python -m interfuser_lite generate ...`"
        )
    from interfuser_lite.data import MinitownDataset

    return MinitownDataset(root, augment=augment, seed=seed)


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


TURN_LATERAL_M = 4.0  # [m] a frame "turns" when its last waypoint (20 m ahead) lies this far to a side


def label_arrays(dataset, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Per-frame label arrays of a data set, in index order: {key: (N, ...)}.

    A MinitownDataset is read shard by shard (labels only, no images decoded); any other
    data set item by item."""
    parts: dict[str, list] = {k: [] for k in keys}
    if not hasattr(dataset, "shard_arrays"):
        items = [dataset[i] for i in range(len(dataset))]
        return {k: np.stack([np.asarray(it[k]) for it in items]) for k in keys}
    for s in range(len(dataset.shards)):
        arrays = dataset.shard_arrays(s)
        for k in keys:
            parts[k].append(np.asarray(arrays[k]))
    return {k: np.concatenate(v) for k, v in parts.items()}


def traffic_pos_weight(traffic: np.ndarray, max_weight: float = 100.0) -> torch.Tensor:
    """(3,) negative/positive ratio of each traffic output over the training frames (N, 3), capped."""
    pos = traffic.astype(np.float64).mean(axis=0)
    ratio = (1.0 - pos) / np.maximum(pos, 1e-6)
    return torch.tensor(np.clip(ratio, 1.0, max_weight), dtype=torch.float32)


def turn_weights(waypoints: np.ndarray, traffic: np.ndarray, weight: float) -> np.ndarray:
    """(N,) sampling weight per frame: `weight` where the plan turns (|y| of the last waypoint
    > TURN_LATERAL_M) or the ego is in a junction, 1 elsewhere. waypoints (N, 10, 2) ego [m]."""
    turning = (np.abs(waypoints[:, -1, 1]) > TURN_LATERAL_M) | (traffic[:, 2] > 0.5)
    return np.where(turning, float(weight), 1.0)


class EpochSampler(torch.utils.data.Sampler):
    """This process's share of one epoch's seeded permutation, optionally skipping batches.

    The order of epoch e is randperm(n) seeded by (seed, e), so a run resumed mid-epoch
    sees exactly the frames it would have seen; under DDP rank r takes every world-th
    index (the DistributedSampler rule), cut to whole batches so every rank steps alike.
    """

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 weights: np.ndarray | None = None):
        self.n, self.batch_size, self.seed, self.rank, self.world = n, batch_size, seed, rank, world
        self.batches_per_epoch = n // world // batch_size
        self.epoch, self.skip_batches = 0, 0
        # weights (n,): an epoch is n draws with replacement, frame i with probability ~ weights[i]
        self.weights = None if weights is None else torch.as_tensor(np.asarray(weights, dtype=np.float64))

    def set_epoch(self, epoch: int, skip_batches: int = 0) -> None:
        self.epoch, self.skip_batches = epoch, skip_batches

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        if self.weights is None:
            perm = torch.randperm(self.n, generator=g)
        else:
            perm = torch.multinomial(self.weights, self.n, replacement=True, generator=g)
        mine = perm[self.rank :: self.world][: self.batches_per_epoch * self.batch_size]
        return iter(mine[self.skip_batches * self.batch_size :].tolist())

    def __len__(self) -> int:
        return (self.batches_per_epoch - self.skip_batches) * self.batch_size


def train(cfg: TrainConfig, train_set=None, val_set=None) -> dict:
    """Run (or resume) a training run. Datasets default to MinitownDataset(cfg.data / cfg.val).

    Validation and checkpoints happen at the end of every epoch and, with val_every > 0,
    every val_every steps. Returns {"best": best validation entry (or the last one without
    a validation set), "last": the last entry, "out": run dir, "steps": optimizer steps}.
    """
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    rank, world, local_rank, device = setup_distributed(cfg.device)
    main_process = rank == 0
    try:
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        out = Path(cfg.out)
        if train_set is None:
            if cfg.data is None:
                raise ValueError("no training data: pass --data DIR")
            train_set = open_dataset(cfg.data, augment=cfg.augment, seed=cfg.seed)
        if val_set is None and cfg.val is not None:
            val_set = open_dataset(cfg.val, augment=False)
        mcfg = model_config_for(cfg)
        for name, ds in (("--data", train_set), ("--val", val_set)):
            check_goal_rule(name, ds, mcfg)
        if len(train_set) < cfg.batch_size * world:
            raise ValueError(f"training set has {len(train_set)} frames, fewer than one batch "
                             f"({cfg.batch_size} x {world} processes); lower --batch-size")
        if main_process:   # only once the inputs are known good: a failed start leaves no empty run folder
            out.mkdir(parents=True, exist_ok=True)

        model = InterFuserLite(mcfg).to(device)
        optimizer = torch.optim.AdamW(parameter_groups(model, cfg.lr, cfg.backbone_lr_ratio, cfg.weight_decay))
        history = {"train": [], "val": []}
        epoch, batches_done, step, best = 0, 0, 0, None
        last_path = out / "last.pt"
        if cfg.resume:
            if not last_path.exists():
                raise FileNotFoundError(f"--resume: no checkpoint at {last_path}; start without --resume")
            ckpt = read_checkpoint(last_path, map_location=str(device))
            if ModelConfig.from_dict(ckpt["config"]) != mcfg:
                raise ValueError(f"--resume: {last_path} was trained with another model config; "
                                 "use the same --preset and ablation flags, or a new --out")
            model.load_state_dict(ckpt["model"])
            optimizer.load_state_dict(ckpt["optimizer"])
            epoch, batches_done, step = ckpt["epoch"], ckpt["batches_done"], ckpt["step"]
            best, history = ckpt["best"], ckpt["history"]
            torch.set_rng_state(ckpt["torch_rng"])
        elif cfg.init_from:
            init = load_pretrained(cfg.init_from, map_location=str(device))
            # the goal rule changes what the goal input means, not a weight: fine-tuning may change it
            if init.cfg.replace(goal_lookahead_m=mcfg.goal_lookahead_m) != mcfg:
                raise ValueError(f"--init-from: {cfg.init_from} has another model config than --preset "
                                 f"{cfg.preset} with these ablation flags; use a matching checkpoint")
            model.load_state_dict(init.state_dict())

        raw_model = model
        if world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            model = DDP(model, device_ids=[local_rank] if device.type == "cuda" else None)

        pos_weight, weights = None, None
        if cfg.balance_traffic or cfg.turn_weight != 1.0:
            lab = label_arrays(train_set, ("waypoints", "traffic"))
            if cfg.balance_traffic:
                pos_weight = traffic_pos_weight(lab["traffic"]).to(device)
            if cfg.turn_weight != 1.0:
                weights = turn_weights(lab["waypoints"], lab["traffic"], cfg.turn_weight)
            if main_process:
                log(out, "not in the paper: "
                    + (f"traffic BCE pos_weight {[round(float(w), 1) for w in pos_weight]} " if pos_weight is not None
                       else "")
                    + (f"turning/junction frames x{cfg.turn_weight:g} ({(weights > 1).mean():.1%} of the frames)"
                       if weights is not None else ""))
        sampler = EpochSampler(len(train_set), cfg.batch_size, cfg.seed, rank, world, weights)
        pin = device.type == "cuda"
        loader = DataLoader(train_set, batch_size=cfg.batch_size, sampler=sampler, drop_last=True,
                            num_workers=cfg.workers, pin_memory=pin, persistent_workers=False)
        val_loader = None
        if val_set is not None and main_process:
            val_loader = DataLoader(val_set, batch_size=cfg.batch_size, shuffle=False,
                                    num_workers=cfg.workers, pin_memory=pin)
        steps_per_epoch = sampler.batches_per_epoch
        total_steps = cfg.epochs * steps_per_epoch
        if cfg.max_steps is not None:
            total_steps = min(total_steps, cfg.max_steps)
        warmup_steps = max(1, int(WARMUP_FRACTION * total_steps))

        if main_process:
            atomic.write_text(out / "config.json", json.dumps(
                {"train": asdict(cfg), "model": mcfg.to_dict(), "parameters": count_parameters(raw_model),
                 "world_size": world, "device": str(device), "threads": torch.get_num_threads()}, indent=2))
            log(out, f"{'resume at step ' + str(step) if cfg.resume else 'start'}: preset {cfg.preset}, "
                     f"{count_parameters(raw_model):,} parameters, {len(train_set)} training frames, "
                     f"{steps_per_epoch} steps/epoch x {cfg.epochs} epochs -> {total_steps} steps "
                     + (f"(warm-up {warmup_steps}), " if not cfg.time_budget_min else
                        f"or {cfg.time_budget_min:g} min, whichever ends first (the schedule follows the "
                        f"clock: warm-up over the first {WARMUP_FRACTION:.0%}), ")
                     + f"{world} process(es) on {device}, {torch.get_num_threads()} threads")
        t_start = time.time() - (history["train"][-1]["time_s"] if history["train"] else 0.0)

        def validate_and_checkpoint(epoch: int, batches_done: int, plot: bool = True) -> dict:
            """Rank 0: validate, save last (and best), metrics, curves; all ranks meet after."""
            nonlocal best
            entry = {"epoch": round(epoch + batches_done / steps_per_epoch, 4), "step": step,
                     "time_s": round(time.time() - t_start, 1)}
            if main_process:
                if val_loader is not None:
                    entry.update(evaluate(raw_model, val_loader, device))
                    history["val"].append(entry)
                improved = val_loader is None or best is None or entry["total"] < best["total"]
                if improved:
                    best = entry
                ckpt = {"format": CHECKPOINT_FORMAT, "config": mcfg.to_dict(), "model": raw_model.state_dict(),
                        "optimizer": optimizer.state_dict(), "epoch": epoch, "batches_done": batches_done,
                        "step": step, "best": best, "history": history,
                        "train_config": json.loads(json.dumps(asdict(cfg))), "torch_rng": torch.get_rng_state()}
                atomic.save_torch(last_path, ckpt)
                if improved:
                    atomic.save_torch(out / "best.pt", ckpt)
                    atomic.save_torch(out / "model.pt", {"format": CHECKPOINT_FORMAT, "config": mcfg.to_dict(),
                                                         "model": raw_model.state_dict(), "metrics": entry})
                atomic.write_text(out / "metrics.json", json.dumps(history["val"] or [entry], indent=2))
                if plot and history["train"]:
                    plot_curves(history, out / "curves.png")
                log(out, "validation " + " ".join(f"{k}={_fmt(v)}" for k, v in entry.items()))
            if world > 1:
                import torch.distributed as dist

                dist.barrier()
            return entry

        budget_s = 60 * cfg.time_budget_min if cfg.time_budget_min else None

        def out_of_time() -> bool:
            """Rank 0's clock decides for every rank (a split decision would hang DDP)."""
            if budget_s is None:
                return False
            stop = torch.tensor([float(time.time() - t_start >= budget_s)])
            if world > 1:
                import torch.distributed as dist

                dist.broadcast(stop, src=0)
            return bool(stop.item())

        last_entry = None
        while epoch < cfg.epochs and step < total_steps and not out_of_time():
            sampler.set_epoch(epoch, skip_batches=batches_done)
            if hasattr(train_set, "set_epoch"):  # MinitownDataset seeds augmentation by (seed, epoch, index)
                train_set.set_epoch(epoch)
            model.train()
            acc: dict[str, float] = {}
            n_acc = 0
            bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not main_process,
                       initial=batches_done, total=steps_per_epoch, mininterval=5.0, dynamic_ncols=True)
            for batch in bar:
                at = step if budget_s is None else (
                    schedule_progress(step, total_steps, time.time() - t_start, budget_s) * total_steps)
                factor = lr_factor(at, total_steps, warmup_steps)
                for g in optimizer.param_groups:
                    g["lr"] = g["base_lr"] * factor
                parts = train_step(model, to_device(batch, device), optimizer, cfg.grad_clip, pos_weight)
                step += 1
                batches_done += 1
                for k, v in parts.items():
                    acc[k] = acc.get(k, 0.0) + v
                n_acc += 1
                if step % cfg.log_every == 0 or step == total_steps:
                    row = {k: v / n_acc for k, v in acc.items()}
                    row.update(step=step, epoch=epoch + batches_done / steps_per_epoch,
                               lr=optimizer.param_groups[-1]["lr"], time_s=time.time() - t_start)
                    history["train"].append(row)
                    bar.set_postfix(loss=f"{row['total']:.3f}", pt=f"{row['pt']:.3f}", map=f"{row['map']:.3f}")
                    acc, n_acc = {}, 0
                if step >= total_steps or batches_done == steps_per_epoch:
                    break
                if out_of_time():
                    break
                if cfg.val_every and step % cfg.val_every == 0:
                    last_entry = validate_and_checkpoint(epoch, batches_done, plot=step % (4 * cfg.val_every) == 0)
                    model.train()
            bar.close()
            if batches_done == steps_per_epoch:
                epoch, batches_done = epoch + 1, 0
            last_entry = validate_and_checkpoint(epoch, batches_done)
        if main_process:
            log(out, f"done: {step} steps in {time.time() - t_start:.0f} s; best at step "
                     f"{best['step'] if best else None}; run directory {out}")
        return {"best": best, "last": last_entry, "out": str(out), "steps": step}
    finally:
        if is_distributed():
            import torch.distributed as dist

            dist.destroy_process_group()


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def log(out: Path, line: str) -> None:
    """Print a line and append it to out/log.txt (the run's human-readable log)."""
    line = time.strftime("%Y-%m-%d %H:%M:%S ") + line
    print(line, flush=True)
    with open(out / "log.txt", "a") as f:
        f.write(line + "\n")


# ----------------------------------------------------------------------------- CLI
class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and every option's default."""


def add_commands(subparsers) -> None:
    """Register `train` on the package CLI."""
    p = subparsers.add_parser("train", help="train InterFuserLite (CPU, GPU or torchrun)",
                              description=__doc__, formatter_class=_HelpFormatter)
    d = TrainConfig()
    p.add_argument("--data", required=True, help="training set directory (with manifest.json)")
    p.add_argument("--val", default=None, help="validation set directory")
    p.add_argument("--preset", default=d.preset, choices=sorted(PRESETS),
                   help="model size: lite (trains on a CPU) or paper (d 256, 6 layers, ResNet-50/18)")
    p.add_argument("--epochs", type=int, default=d.epochs, help="passes over the training set")
    p.add_argument("--out", default=d.out, help="run directory")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help="per process")
    p.add_argument("--lr", type=float, default=d.lr, help="transformer learning rate")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--workers", type=int, default=d.workers, help="DataLoader workers")
    p.add_argument("--seed", type=int, default=d.seed, help="initialisation, data order and augmentation")
    p.add_argument("--device", default=d.device, choices=("auto", "cpu", "cuda"), help="auto: cuda if available")
    p.add_argument("--no-augment", action="store_true", help="turn off scaling and colour jitter")
    p.add_argument("--log-every", type=int, default=d.log_every, help="steps between training-loss log lines")
    p.add_argument("--val-every", type=int, default=d.val_every,
                   help="also validate + checkpoint every N steps (resume continues mid-epoch)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--time-budget-min", type=float, default=None,
                   help="stop after this many minutes; the lr schedule follows the clock (not step-reproducible)")
    r = p.add_argument_group("recipe switches not in the paper (default: off, the paper's recipe)")
    r.add_argument("--balance-traffic", action="store_true",
                   help="weight each traffic output's positives by the training set's negative/positive ratio")
    r.add_argument("--turn-weight", type=float, default=1.0,
                   help="draw frames whose plan turns or that lie in a junction this many times as often (default 1)")
    r.add_argument("--goal-lookahead-m", type=float, default=0.0,
                   help="the goal input is the first goal point at least this far away (0: the next goal, as in "
                        "the paper); the data must be generated with the same value")
    r.add_argument("--init-from", default=None,
                   help="start from this checkpoint's weights (a fresh optimizer and schedule); default: random init")
    g = p.add_argument_group("ablations (paper tables 3 and 4)")
    g.add_argument("--sensors", default=None, choices=sorted(SENSOR_SUBSETS), help="sensor subset")
    g.add_argument("--no-sensor-embedding", action="store_true", help="drop the learned sensor embedding")
    g.add_argument("--no-position-encoding", action="store_true", help="drop the 2D sine position encoding")
    g.add_argument("--concat-views", action="store_true", help="the three RGB views stacked as one image")
    g.add_argument("--view-mask", action="store_true", help="no attention between views (block-diagonal mask)")
    p.set_defaults(func=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    overrides = {}
    if args.sensors:
        overrides["sensors"] = SENSOR_SUBSETS[args.sensors]
    if args.no_sensor_embedding:
        overrides["use_sensor_embedding"] = False
    if args.no_position_encoding:
        overrides["use_position_encoding"] = False
    if args.concat_views:
        overrides["concat_views"] = True
    if args.view_mask:
        overrides["view_mask"] = True
    if args.goal_lookahead_m:
        overrides["goal_lookahead_m"] = args.goal_lookahead_m
    max_steps = args.max_steps
    if fast_mode() and max_steps is None:
        max_steps = 5  # CI: a smoke run
    cfg = TrainConfig(data=args.data, val=args.val, preset=args.preset, epochs=args.epochs, out=args.out,
                      resume=args.resume, batch_size=args.batch_size, lr=args.lr, max_steps=max_steps,
                      workers=args.workers, seed=args.seed, device=args.device, augment=not args.no_augment,
                      log_every=args.log_every, val_every=args.val_every, threads=args.threads,
                      time_budget_min=args.time_budget_min,
                      model_overrides=overrides, balance_traffic=args.balance_traffic, turn_weight=args.turn_weight,
                      init_from=args.init_from)
    result = train(cfg)
    if result["best"] is not None and int(os.environ.get("RANK", 0)) == 0:
        keys = ("waypoint_l1_m", "detection_f1", "light_accuracy", "stop_accuracy", "junction_accuracy")
        print(json.dumps({k: result["best"][k] for k in keys if k in result["best"]}))
    return 0


if __name__ == "__main__":
    from interfuser_lite.__main__ import main

    sys.exit(main(["train", *sys.argv[1:]]))
