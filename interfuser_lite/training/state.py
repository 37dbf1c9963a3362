"""A training run's state (`TrainState`: what the loop changes, saved for --resume) and its
fixed setup (`Run`: what the loop reads), for `interfuser_lite.training.trainer`.

`TrainState.save` writes the full checkpoint (`last.pt`, `best.pt`: weights, optimizer,
epoch, step within it, best entry, history, torch's RNG state) and `load` continues from
it; `save_weights` writes `model.pt`, the weights, config and metrics that
`model.load_checkpoint` reads.

How a run stops early: Ctrl-C (`StopFlag`, installed by `stop_on_interrupt`) lets the step in
progress finish, saves last.pt at that step and raises `TrainingStopped`; a loss or gradient
that is not finite raises `NonFiniteLoss` before its step is taken, so the last checkpoint
written stays the last good one.
"""
from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import torch.nn as nn

from interfuser_lite import atomic
from interfuser_lite.model import InterFuserLite, ModelConfig
from interfuser_lite.model.checkpoint import CHECKPOINT_FORMAT, read_checkpoint
from interfuser_lite.training.sampling import EpochSampler

if TYPE_CHECKING:
    from interfuser_lite.training.config import TrainConfig


@dataclass
class TrainState:
    """What a run changes as it goes: weights, optimizer, position in the data, best entry,
    history (and torch's RNG, saved with it). `save` / `load` are the resume file (last.pt)."""

    cfg: TrainConfig
    model: InterFuserLite            # the raw model (not the DDP wrapper)
    optimizer: torch.optim.Optimizer
    epoch: int = 0
    batches_done: int = 0            # optimizer steps taken in the current epoch
    step: int = 0                    # optimizer steps taken in all
    best: dict | None = None         # the validation entry with the lowest total loss so far
    history: dict = field(default_factory=lambda: {"train": [], "val": []})

    def save(self, path: Path, *copies: Path) -> None:
        """The full checkpoint (weights, optimizer, loop position, history, RNG) to `path` and `copies`."""
        ckpt = {"format": CHECKPOINT_FORMAT, "config": self.model.cfg.to_dict(), "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(), "epoch": self.epoch, "batches_done": self.batches_done,
                "step": self.step, "best": self.best, "history": self.history,
                "train_config": json.loads(json.dumps(asdict(self.cfg))), "torch_rng": torch.get_rng_state()}
        for p in (path, *copies):
            atomic.save_torch(p, ckpt)

    def save_weights(self, path: Path, metrics: dict) -> None:
        """The weights, config and validation metrics only: what `load_checkpoint` reads (model.pt)."""
        atomic.save_torch(path, {"format": CHECKPOINT_FORMAT, "config": self.model.cfg.to_dict(),
                                 "model": self.model.state_dict(), "metrics": metrics})

    def load(self, path: Path, device: torch.device) -> None:
        """Continue from a checkpoint `save` wrote (the model config must be this run's)."""
        if not path.exists():
            raise FileNotFoundError(f"--resume: no checkpoint at {path}; start without --resume")
        ckpt = read_checkpoint(path, map_location=str(device))
        if ModelConfig.from_dict(ckpt["config"]) != self.model.cfg:
            raise ValueError(f"--resume: {path} was trained with another model config; "
                             "use the same --preset and ablation flags, or a new --out")
        self.model.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.epoch, self.batches_done, self.step = ckpt["epoch"], ckpt["batches_done"], ckpt["step"]
        self.best, self.history = ckpt["best"], ckpt["history"]
        torch.set_rng_state(ckpt["torch_rng"])


class NonFiniteLoss(ValueError):
    """A training step's loss or gradient norm is NaN or infinite (the step was not taken)."""


class TrainingStopped(Exception):
    """Ctrl-C stopped the run after a whole step; `step` is the one last.pt now holds."""

    def __init__(self, message: str, step: int) -> None:
        super().__init__(message)
        self.step = step


@dataclass
class StopFlag:
    """Set by the first Ctrl-C; the loop reads it after every step."""

    requested: bool = False


@contextmanager
def stop_on_interrupt(flag: StopFlag, enabled: bool = True) -> Iterator[StopFlag]:
    """While inside, the first SIGINT (Ctrl-C) sets `flag.requested` instead of raising, so the step
    in progress ends whole and can be saved; a second one raises KeyboardInterrupt at once. Only in
    the main thread (signal handlers cannot be set elsewhere: a Dask worker's thread keeps the
    default) and when `enabled` (not under torchrun, which stops its workers itself)."""
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield flag
        return

    main_pid = os.getpid()

    def handler(signum, frame):
        if os.getpid() != main_pid:
            return   # a DataLoader worker forked from here (a terminal's Ctrl-C reaches them all): the loop decides
        if flag.requested:
            raise KeyboardInterrupt
        flag.requested = True
        print("\nCtrl-C: stopping after this step and saving it (press again to stop at once)", flush=True)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class Run:
    """What a run fixes at its start: the loop reads it and never changes it (but for `stop`, which
    Ctrl-C sets)."""

    cfg: TrainConfig
    out: Path
    device: torch.device
    rank: int
    world: int
    model: nn.Module                 # what is stepped: the model, or its DDP wrapper under torchrun
    sampler: EpochSampler
    loader: torch.utils.data.DataLoader
    val_loader: torch.utils.data.DataLoader | None   # rank 0 only
    total_steps: int
    warmup_steps: int
    pos_weight: torch.Tensor | None  # --balance-traffic
    prefetch: bool = False           # the next batch loads in a thread during this step
    t_start: float = 0.0             # wall clock [s] of step 0 (earlier than now on a resume)
    stop: StopFlag = field(default_factory=StopFlag)

    @property
    def main_process(self) -> bool:
        return self.rank == 0

    @property
    def steps_per_epoch(self) -> int:
        return self.sampler.batches_per_epoch

    @property
    def stop_after_s(self) -> float | None:
        """--stop-after-min in seconds (None: the run ends by its epochs and steps only)."""
        return 60 * self.cfg.stop_after_min if self.cfg.stop_after_min else None

    def out_of_time(self) -> bool:
        """Rank 0's clock decides for every rank (a split decision would hang DDP)."""
        if self.stop_after_s is None:
            return False
        stop = torch.tensor([float(time.time() - self.t_start >= self.stop_after_s)])
        if self.world > 1:
            import torch.distributed as dist

            dist.broadcast(stop, src=0)
        return bool(stop.item())


def fmt_value(v) -> str:
    """A log value: floats to 4 significant digits."""
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def log(out: Path, line: str, echo: bool = True) -> None:
    """Print a line (unless not `echo`: the caller reports it) and append it to out/log.txt (the run's
    human-readable log)."""
    line = time.strftime("%Y-%m-%d %H:%M:%S ") + line
    if echo:
        print(line, flush=True)
    with open(out / "log.txt", "a") as f:
        f.write(line + "\n")


def stopped(state: TrainState, run: Run) -> TrainingStopped:
    """Ctrl-C: last.pt saved at the step just finished, the log told; returns the exception to raise."""
    if run.main_process:
        state.save(run.out / "last.pt")
        log(run.out, f"stopped by Ctrl-C at step {state.step}; last.pt saved", echo=False)
    return TrainingStopped(f"stopped at step {state.step} ({run.out / 'last.pt'} saved); resume with --resume "
                           "(the same command with --resume added)", state.step)


def non_finite(err: NonFiniteLoss, state: TrainState, run: Run) -> ValueError:
    """A loss that is not finite: the one line that says so, where the last good checkpoint is and what
    to change (also in the log); returns the exception to raise."""
    from interfuser_lite.training.run_folder import run_step

    last = run.out / "last.pt"
    kept = f"the last good checkpoint is {last} ({run_step(run.out)})" if last.is_file() else \
        "no checkpoint was written yet"
    line = (f"{err} at step {state.step + 1}: the run stopped; {kept}; lower --lr (now {run.cfg.lr:g}) or check "
            "the data for NaN values, then train again (into another --out, or with --force)")
    if run.main_process:
        log(run.out, line, echo=False)
    return ValueError(line)
