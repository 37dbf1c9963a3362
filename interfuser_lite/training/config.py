"""What a training run is asked to do: `TrainConfig` (every field a `train` flag, its help and
default written once), the ranges its numbers must lie in (`LIMITS`), the ablation flags that
fill `model_overrides` (`MODEL_FLAGS`, paper Tables 2 and 3) and the model config they give."""
from __future__ import annotations

import math
from dataclasses import dataclass

from interfuser_lite.model import PRESETS, SENSOR_SUBSETS, ModelConfig
from interfuser_lite.options import opt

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
    preset: str = opt("lite", "model size: lite (trains on a CPU) or paper (d 256, 6 layers, ResNet-50/18; its data: "
                      "generate --preset paper; it drives on the paper's 800x600 cameras)",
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
    stop_after_min: float | None = opt(None, "stop after this many minutes of wall-clock time, or at the end of "
                                             "--epochs / --max-steps if sooner; the lr schedule then follows the "
                                             "clock, so that its cosine ends on time (not step-reproducible)")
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
    init_partial: str | None = opt(None, "start from this checkpoint's weights where the model has them (an "
                                         "ablation variant of its model): a tensor of another shape keeps its "
                                         "initialisation, one the model lacks is dropped; not with --init-from",
                                   group=RECIPE)
    train_only: str | None = opt(None, "train only these modules of the model (comma-separated top-level names, "
                                       "e.g. waypoint_head) from --init-from's weights: the rest keeps them exactly, "
                                       "its BatchNorm statistics and dropout in eval mode; default: the whole model",
                                 group=RECIPE)

    def __post_init__(self) -> None:
        check_numbers(self)
        if self.init_from and self.init_partial:
            raise ValueError("--init-from and --init-partial both name a starting checkpoint: give one (--init-from "
                             "for the same model config, --init-partial for an ablation variant of it)")


# Numeric fields and the values they allow (a NaN or an infinity never): refused when the config is made,
# before any file is written. (field, lowest, the lowest itself allowed, highest or None).
LIMITS = (("epochs", 1, True, None), ("batch_size", 1, True, None), ("max_steps", 1, True, None),
          ("workers", 0, True, None), ("log_every", 1, True, None), ("val_every", 0, True, None),
          ("threads", 1, True, None), ("lr", 0, False, None), ("backbone_lr_ratio", 0, True, None),
          ("weight_decay", 0, True, None), ("grad_clip", 0, False, None), ("stop_after_min", 0, False, None),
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


def model_config_for(cfg: TrainConfig) -> ModelConfig:
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[cfg.preset].replace(**cfg.model_overrides)
