"""Config dataclasses whose fields are their command's options, written once.

A field made with `opt(default, help, ...)` carries its CLI flag, help text and argparse keywords
(choices, metavar, ...) in its metadata; `add_options` turns every such field of a dataclass into
one `add_argument`, and `cli_values` reads the parsed values back by field name. `train.TrainConfig`
(`train`) and `driving.config.DrivingConfig` (`drive`, `evaluate`) are built this way, as cleanrl's
`Args`. `check_names` turns a misspelled option given in Python into an error that lists the valid
ones. Standard library only: anyone may import this module (docs/ARCHITECTURE.md).
"""
from __future__ import annotations

import argparse
import difflib
import typing
from dataclasses import Field, field, fields
from typing import Any, Iterable


def opt(default: Any, help: str, flag: str | None = None, group: str | None = None, **argparse_kw) -> Any:
    """A config field and its CLI flag, written once: `help` and `argparse_kw` go to add_argument;
    the flag is `--field-name` unless `flag` names another; `flag=""`: no flag; `group`: the
    title of the argument group it is listed under (None: the command's own options)."""
    meta = {"help": help, "flag": flag, "group": group, "argparse": argparse_kw}
    if isinstance(default, (dict, list)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


def flag_of(f: Field) -> str:
    """The CLI flag of a config field ("" for none)."""
    flag = f.metadata["flag"]
    return f"--{f.name.replace('_', '-')}" if flag is None else flag


def add_options(cls: type, groups: dict[str | None, Any]) -> None:
    """One option per flagged field of the dataclass `cls`, in field order, added to
    `groups[field's group]` (groups[None]: the parser itself; a missing group is made there).

    A bool field is a switch: `store_true` when its default is False, else `store_false` (its flag
    then says what turning it off means, e.g. `--no-augment`); any other field takes a value of
    its annotation's type (the first non-None member of a union such as `float | None`).
    """
    hints = typing.get_type_hints(cls)
    for f in fields(cls):
        if not flag_of(f):
            continue
        kw = {"dest": f.name, "help": f.metadata["help"], **f.metadata["argparse"]}
        if hints[f.name] is bool:
            kw["action"] = "store_false" if f.default else "store_true"
        else:
            kinds = [t for t in typing.get_args(hints[f.name]) if t is not type(None)] or [hints[f.name]]
            kw.update(type=kinds[0], default=f.default)
        group = f.metadata["group"]
        if group not in groups:
            groups[group] = groups[None].add_argument_group(group)
        groups[group].add_argument(flag_of(f), **kw)


def cli_values(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """{field name: parsed value} for every flagged field of `cls` (what add_options added)."""
    return {f.name: getattr(args, f.name) for f in fields(cls) if flag_of(f)}


def check_names(cls: type, names: Iterable[str], what: str) -> None:
    """ValueError for the first name that is not a field of `cls`, listing the valid ones (and the
    closest, for a misspelling); `what` names the options in the message ("driving option")."""
    valid = [f.name for f in fields(cls)]
    for name in names:
        if name not in valid:
            close = difflib.get_close_matches(str(name), valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"unknown {what} {name!r}{hint}; the valid ones are: {', '.join(valid)}")
