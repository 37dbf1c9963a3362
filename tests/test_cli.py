"""The command line speaks to a user: a top-level help with one example per command, every
option's choices and default in --help, progress and a clear summary from `drive`."""
from __future__ import annotations

import json

import pytest

from interfuser_lite.__main__ import build_parser, main


def _help(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return capsys.readouterr().out


def test_top_level_help_lists_every_command_with_an_example(capsys):
    text = _help([], capsys)
    for command in ("generate", "sample", "train", "drive", "evaluate", "course"):
        assert f"  {command} " in text and f"python -m interfuser_lite {command}" in text, command
    assert "add_commands" not in text


@pytest.mark.parametrize("command", ["drive", "evaluate"])
def test_drive_and_evaluate_help_show_choices_and_defaults(command, capsys):
    text = " ".join(_help([command], capsys).split())
    for word in ("town05 (held out)", "town01", "dusk (held out)", "clear_noon", "interfuser", "oracle", "expert",
                 "(default: town05)", "(default: runs/", "(default: lp)", "{lp,reference,none}"):
        assert word in text, f"{command} --help lacks {word!r}"


def test_every_option_of_every_command_has_a_help_text(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.dest in ("help", "course_command"):
                continue
            assert action.help, f"{name} {action.option_strings}: no help text"
    assert "SPEC" not in _help(["train"], capsys)   # cites no document outside the repository


def test_drive_shows_progress_and_ends_with_the_output_folder(tmp_path, capsys):
    out = tmp_path / "drive"
    assert main(["drive", "--town", "town05", "--route", "short-00", "--agent", "expert", "--max-steps", "60",
                 "--no-animation", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.splitlines()[0])
    assert summary["out"] == str(out) and summary["end_reason"] == "max_steps"
    assert summary["adversarial_events"] >= 1 and summary["infractions"] == 0 and "events" not in summary
    assert len(captured.out.splitlines()) == 1 and (out / "metrics.json").exists()
    assert "drive town05 short-00" in captured.err            # the progress bar


@pytest.mark.parametrize("command", ["drive", "evaluate"])
def test_drive_and_evaluate_options_are_generated_from_the_driving_config(command, capsys):
    """Every flagged DrivingConfig field is an option of drive and evaluate, with its help and default."""
    from dataclasses import fields

    from interfuser_lite.driving.config import DrivingConfig
    from interfuser_lite.options import flag_of

    text = " ".join(_help([command], capsys).split())
    flags = [flag_of(f) for f in fields(DrivingConfig) if flag_of(f)]
    assert {"--controller", "--safety-factor", "--lp-form", "--lp-solver", "--no-deadlock-timeouts",
            "--curve-lat-acc", "--threads", "--checkpoint"} <= set(flags)
    for f in fields(DrivingConfig):
        if flag_of(f):
            assert flag_of(f) in text and " ".join(f.metadata["help"].split()[:4]) in text, f.name
    assert "{paper,consistent}" in text and "{closed,cvxpy}" in text and "(default: 1.0)" in text


@pytest.mark.parametrize("argv, message", [
    (["drive", "--threads", "0"], "error: --threads must be a whole number >= 1"),
    (["drive", "--safety-factor", "inf"], "error: --safety-factor must be a finite number > 0"),
    (["evaluate", "--safety-factor", "nan"], "error: --safety-factor must be a finite number > 0"),
    (["evaluate", "--curve-lat-acc", "-2"], "error: --curve-lat-acc must be a finite number > 0"),
])
def test_a_bad_driving_option_is_one_line_before_any_work(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*argv, "--agent", "oracle", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(message) and len(err.splitlines()) == 1 and "LPParams" not in err
    assert not out.exists()


@pytest.mark.parametrize("argv", [["drive"], ["evaluate"], ["train", "--data", "x"]])
def test_an_unknown_option_shows_the_commands_usage(argv, capsys):
    command = argv[0]
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--bogus"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and f"usage: python -m interfuser_lite {command}" in err
    assert f"python -m interfuser_lite {command}: error: unrecognized arguments: --bogus" in err
