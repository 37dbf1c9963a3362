"""The command line: `python -m interfuser_lite COMMAND ...`.

Each module that owns a command exposes `add_commands(subparsers)`; the parser sets
`func` for the chosen command. Modules are listed here in data-flow order.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

_COMMAND_MODULES = (
    "interfuser_lite.data",         # generate, sample
    "interfuser_lite.train",        # train
    "interfuser_lite.evaluate",     # drive, evaluate
    "interfuser_lite.course.build", # course build
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m interfuser_lite", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:  # a module not written yet offers no command
            continue
        module = importlib.import_module(name)
        module.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as err:
        # User errors (unknown town, missing checkpoint, corrupt shard) print one clear line.
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
