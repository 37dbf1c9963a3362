"""The learner's progress (interfuser_lite.course.progress): every check run in the workspace
leaves one record in work/progress.jsonl, none elsewhere; `course progress` reports and draws it."""
from __future__ import annotations

import builtins
import io
import json
import os
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest

from interfuser_lite.__main__ import main
from interfuser_lite.checks.lesson07 import check
from interfuser_lite.course import progress, workspace
from interfuser_lite.driving import decode

REPO = Path(__file__).resolve().parents[1]


def _stub(*args, **kwargs):
    raise NotImplementedError("Lesson 07, task 3: a stub")


def _wrong(*args, **kwargs):
    return np.zeros(3)


@pytest.fixture()
def work(tmp_path) -> Path:
    """A real workspace, made by the workspace sync from two lessons."""
    lessons = tmp_path / "lessons"
    lessons.mkdir()
    for name in ("00_welcome.ipynb", "07_decoding.ipynb"):
        (lessons / name).write_bytes((REPO / "lessons" / name).read_bytes())
    workspace.sync_workspace(lessons, tmp_path / "work")
    return tmp_path / "work"


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_the_workspace_sync_marks_the_workspace_and_only_it(work):
    assert progress.workspace_here(work) == work
    assert progress.workspace_here(work.parent / "lessons") is None
    assert progress.workspace_here(REPO / "lessons") is None and progress.workspace_here(REPO / "solutions") is None


def test_checks_in_the_workspace_record_lesson_exercise_outcome_and_time_only(work, monkeypatch):
    monkeypatch.chdir(work)      # Jupyter runs the kernel in the notebook's folder
    before = datetime.now(timezone.utc).replace(microsecond=0)
    assert check.local_maxima(decode.local_maxima).outcome == "correct"
    assert check.object_cells(_wrong).outcome != "correct"
    assert check.cell_boxes(_stub).outcome == "not_attempted"
    records = _lines(work / progress.PROGRESS_FILE)
    assert [(r["lesson"], r["exercise"], r["outcome"]) for r in records] == [
        (7, "local_maxima", "correct"), (7, "object_cells", records[1]["outcome"]), (7, "cell_boxes", "not_attempted")]
    assert all(set(r) == {"lesson", "exercise", "outcome", "utc"} for r in records)     # no code, no message
    for r in records:
        when = datetime.strptime(r["utc"], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=timezone.utc)
        assert before <= when <= datetime.now(timezone.utc)


def test_checks_outside_a_workspace_write_nothing(tmp_path, monkeypatch):
    for folder in (tmp_path / "lessons", tmp_path / "solutions", tmp_path):
        folder.mkdir(exist_ok=True)
        monkeypatch.chdir(folder)
        before = sorted(tmp_path.rglob("*"))
        assert check.local_maxima(decode.local_maxima).outcome == "correct"
        assert check.cell_boxes(_stub).outcome == "not_attempted"
        assert sorted(tmp_path.rglob("*")) == before


def test_report_counts_passed_attempted_and_not_started_and_draws_the_figure(work, capsys):
    t = datetime(2026, 12, 20, 17, 0, tzinfo=timezone.utc)
    for exercise, outcome in [("local_maxima", "wrong_values"), ("local_maxima", "correct"),
                              ("local_maxima", "wrong_values"),           # passed once stays passed
                              ("object_cells", "crashed"), ("cell_boxes", "not_attempted")]:
        progress.record(7, exercise, outcome, folder=work, now=t)
    progress.record(0, "to_ego_frame", "correct", folder=work, now=t)
    progress.record(7, "renamed_long_ago", "correct", folder=work, now=t)  # not in the course: ignored
    lessons = progress.report(work)
    out = capsys.readouterr().out
    by_number = {lp.number: lp for lp in lessons}
    assert by_number[7].passed == ["local_maxima"] and by_number[7].attempted == ["object_cells"]
    assert by_number[7].not_started == ["cell_boxes"]          # a check on the stub is not an attempt
    assert by_number[0].passed == ["to_ego_frame"] and by_number[1].passed == []
    assert "07 decoding: passed 1 of 3 (local_maxima); attempted 1 (object_cells); not started 1 (cell_boxes)" in out
    assert "00 welcome: passed 1 of 1 (to_ego_frame)" in out
    total = sum(lp.total for lp in lessons)
    assert f"2 of {total} exercises passed" in out and total >= 30
    png = work / progress.FIGURE_FILE
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not list(work.glob("*.tmp*"))


def test_report_reads_nothing_outside_the_workspace_and_writes_only_its_figure(work, tmp_path, monkeypatch):
    progress.record(7, "local_maxima", "correct", folder=work)
    progress.course_exercises()            # the course's own modules, imported before the spy
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    opened: list[Path] = []
    real_open, real_os_open = builtins.open, os.open

    def spy(file, *args, **kwargs):
        opened.append(Path(os.fspath(file)).resolve())
        return real_open(file, *args, **kwargs)

    def os_spy(file, *args, **kwargs):
        opened.append(Path(os.fspath(file)).resolve())
        return real_os_open(file, *args, **kwargs)

    before = {p for p in tmp_path.rglob("*") if not p.is_relative_to(work)}
    monkeypatch.setattr(builtins, "open", spy)
    monkeypatch.setattr(io, "open", spy)
    monkeypatch.setattr(os, "open", os_spy)
    progress.report(work)
    monkeypatch.undo()
    program = Path(sys.prefix).resolve()          # matplotlib's own fonts are the program, not the learner's
    outside = [p for p in opened if not (p.is_relative_to(work.resolve()) or p.is_relative_to(program))]
    assert opened and not outside, outside
    assert {p for p in tmp_path.rglob("*") if not p.is_relative_to(work)} == before


def test_a_cut_or_damaged_progress_file_costs_only_its_bad_lines(work, capsys):
    path = work / progress.PROGRESS_FILE
    progress.record(7, "local_maxima", "correct", folder=work)
    with open(path, "ab") as f:
        f.write(b"not json at all\n[1, 2]\n\xff\xfe\n" + b'{"lesson": 7, "exercise": "object_ce')   # a crash mid-line
    progress.record(7, "object_cells", "wrong_values", folder=work)   # starts on a fresh line
    found = progress.read_records(work)
    assert [r["exercise"] for r in found.records] == ["local_maxima", "object_cells"] and found.skipped == 4
    lessons = {lp.number: lp for lp in progress.report(work, figure=False)}
    assert lessons[7].passed == ["local_maxima"] and lessons[7].attempted == ["object_cells"]
    assert "skipped 4 damaged line(s)" in capsys.readouterr().out


def test_an_unwritable_or_unreadable_progress_file_never_breaks_a_check(work, monkeypatch, capsys):
    (work / progress.PROGRESS_FILE).mkdir()       # neither appendable nor readable as a file
    monkeypatch.chdir(work)
    result = check.local_maxima(decode.local_maxima)
    assert result.outcome == "correct" and result.passed
    lessons = progress.report(work, figure=False)
    out = capsys.readouterr().out
    assert "could not read" in out and all(lp.passed == [] for lp in lessons)


def test_report_outside_a_workspace_prints_one_line(tmp_path, capsys):
    assert progress.report(tmp_path) is None
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "no workspace here" in out and "make lab" in out
    assert list(tmp_path.iterdir()) == []


def test_progress_cli(work, tmp_path, capsys):
    progress.record(7, "local_maxima", "correct", folder=work)
    assert main(["course", "progress", "--work", str(work)]) == 0
    out = capsys.readouterr().out
    assert "07 decoding: passed 1 of 3" in out and (work / progress.FIGURE_FILE).exists()
    assert main(["course", "progress", "--work", str(tmp_path / "lessons")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a workspace" in err and "course workspace" in err
    assert not (tmp_path / "lessons" / progress.FIGURE_FILE).exists()


def test_progress_help_says_what_it_reads_and_that_it_sends_nothing(capsys):
    with pytest.raises(SystemExit):
        main(["course", "progress", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "sends nothing anywhere" in out and "reads nothing outside the workspace" in out
    assert "python -m interfuser_lite course progress" in out
