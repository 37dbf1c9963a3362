"""The command line: `python -m interfuser_lite COMMAND ...` (each module that owns a command
registers it with `add_commands(subparsers)`, in data-flow order; USAGE is the help text)."""
from __future__ import annotations

import argparse
import importlib
import sys

_COMMAND_MODULES = (
    "interfuser_lite.data",         # generate, sample
    "interfuser_lite.training.cli", # train, validate
    "interfuser_lite.evaluate",     # drive, evaluate
    "interfuser_lite.reproduce",    # reproduce (a package)
    "interfuser_lite.course.cli",   # course build, workspace, run, progress
)


USAGE = """\
interfuser_lite: the InterFuser driving system, small enough to build and train on a CPU.

commands, in the order of the data flow (COMMAND --help shows every option, its choices and default):
  generate   drive the expert in minitown and write a data set of shards
             python -m interfuser_lite generate --towns town01,town02 --frames 2000 --out datasets/small
  sample     (re)make the committed 100-frame sample with raw sensors
             python -m interfuser_lite sample --out datasets/sample
  train      train InterFuserLite (CPU, one GPU, or torchrun)
             python -m interfuser_lite train --data datasets/minitown --val datasets/minitown-val --out runs/lite
  validate   a checkpoint's validation metrics (waypoint L1, detection F1 and recall per kind, traffic)
             python -m interfuser_lite validate --checkpoint runs/lite/model.pt --data datasets/minitown-val
  drive      drive one route and write its metrics and animations
             python -m interfuser_lite drive --town town05 --route short-00 --agent interfuser --out runs/drive
  evaluate   drive a route set over seeds: the paper's table (DS, RC, IS, infractions per km)
             python -m interfuser_lite evaluate --agent oracle --routes short --seeds 0,1,2 --workers 2
             (--time-budget: also where each route's time goes - lights, stop signs, real or phantom objects)
  reproduce  the paper's ablation tables and safety-factor sweep: train every variant, evaluate over
             seeds (Dask: local processes, or --scheduler for a cluster); resumable
             python -m interfuser_lite reproduce --plan
  course     the notebooks: `course build` (solutions/ -> lessons/), `course workspace` (your copy in
             work/), `course run` (execute notebooks), `course progress` (your exercises passed, from work/)
             python -m interfuser_lite course build
"""


class _CommandParser(argparse.ArgumentParser):
    """A command's parser: an option it does not know is reported with the command's usage (argparse
    hands a subcommand's unknown options up to the top-level parser, whose usage lists no option)."""

    def parse_known_args(self, args=None, namespace=None):
        namespace, extra = super().parse_known_args(args, namespace)
        if extra:
            self.error(f"unrecognized arguments: {' '.join(extra)}")
        return namespace, extra


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m interfuser_lite", description=USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_CommandParser)
    for name in _COMMAND_MODULES:
        importlib.import_module(name).add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        # User errors (unknown town, missing checkpoint, corrupt shard, a folder another command holds:
        # atomic.FolderBusy is a ValueError) print one clear line. Anything else (a KeyError, say) is a
        # bug in this code and shows its traceback.
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
