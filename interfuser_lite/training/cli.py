"""The trainer's commands: `train` (one option per `TrainConfig` field, and the ablation flags)
and `validate` (a checkpoint's validation metrics on a data set, as training logs them)."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import torch

from interfuser_lite import atomic, fast_mode
from interfuser_lite.model.checkpoint import load_checkpoint
from interfuser_lite.options import add_options, cli_values
from interfuser_lite.training import trainer
from interfuser_lite.training.config import ABLATIONS, MODEL_FLAGS, RECIPE, TrainConfig
from interfuser_lite.training.run_folder import run_step, verify_shards
from interfuser_lite.training.state import TrainingStopped
from interfuser_lite.training.validation import validation_metrics


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and every option's default."""


def add_commands(subparsers) -> None:
    """Register `train` on the package CLI: one option per TrainConfig field (its metadata) and MODEL_FLAGS."""
    p = subparsers.add_parser("train", help="train InterFuserLite (CPU, GPU or torchrun)",
                              description=trainer.__doc__, formatter_class=_HelpFormatter)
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
    """`validation.validation_metrics` of a checkpoint (None: the pretrained file) on a data set, on the CPU."""
    model = load_checkpoint(None if checkpoint is None else Path(checkpoint))
    dataset = trainer.open_dataset(data, augment=False)
    trainer.check_goal_rule(data, dataset, model.cfg)
    verify_shards("--data", dataset)
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
    return validation_metrics(model, loader, torch.device("cpu"))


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
        result = trainer.train(TrainConfig(**values, model_overrides=overrides))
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

