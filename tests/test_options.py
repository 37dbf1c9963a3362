"""options.py: a config dataclass's fields generate its command's options, written once."""
from __future__ import annotations

import argparse
from dataclasses import dataclass

import pytest

from interfuser_lite.options import add_options, check_names, cli_values, opt


@dataclass
class Toy:
    rate: float = opt(0.5, "a rate")
    name: str | None = opt(None, "a name", choices=("a", "b"))
    fast: bool = opt(False, "go fast")
    careful: bool = opt(True, "turn care off", flag="--reckless")
    steps: int = opt(3, "steps", group="extra")
    hidden: int = opt(7, "no flag", flag="")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_options(Toy, {None: p})
    return p


def test_every_flagged_field_is_an_option_with_its_type_default_and_choices():
    p = _parser()
    assert Toy(**cli_values(p.parse_args([]), Toy)) == Toy()
    args = p.parse_args(["--rate", "2", "--name", "b", "--fast", "--reckless", "--steps", "9"])
    assert cli_values(args, Toy) == {"rate": 2.0, "name": "b", "fast": True, "careful": False, "steps": 9}
    assert "hidden" not in vars(args)
    with pytest.raises(SystemExit):
        p.parse_args(["--name", "c"])
    assert "extra:" in p.format_help() and "--hidden" not in p.format_help()


def test_check_names_lists_the_valid_ones():
    check_names(Toy, ["rate", "steps"], "toy option")
    with pytest.raises(ValueError, match=r"unknown toy option 'rte' \(did you mean 'rate'\?\); the valid ones are: "
                                         r"rate, name, fast, careful, steps, hidden"):
        check_names(Toy, ["rate", "rte"], "toy option")
