"""The learner's progress: every check run in the workspace leaves one line in `work/progress.jsonl`.

`interfuser_lite.checks` calls `record` after each check. It writes only when the kernel's
working directory is the learner's workspace, which Jupyter makes the notebook's folder:
the folder holds the `.workspace.json` that `course workspace` (`make lab`) writes, so the
checks the tests run in `lessons/` and `solutions/` record nothing. A record is one JSON line,

    {"exercise": "local_maxima", "lesson": 7, "outcome": "wrong_values", "utc": "2026-12-20T17:02:11Z"}

the lesson, the exercise, the check's outcome and the time; never code, values or messages.
Each record is appended with one `write` on a file opened O_APPEND, so a crash can cut only
the line being written, never an earlier one; the reader skips a line it cannot parse.

`python -m interfuser_lite course progress` (`report`) reads that file and nothing else of
the learner's, prints per lesson the exercises passed, attempted (checked, not yet correct)
and not started, and draws `work/progress.png`. Nothing is sent anywhere.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable

from interfuser_lite import atomic
from interfuser_lite.course import workspace

PROGRESS_FILE = "progress.jsonl"
FIGURE_FILE = "progress.png"
NOT_STARTED_OUTCOMES = ("not_attempted",)   # the check ran on the stub: nothing tried yet


def workspace_here(folder: str | Path | None = None) -> Path | None:
    """`folder` (default: the working directory) if it is a learner's workspace, else None."""
    folder = Path.cwd() if folder is None else Path(folder)
    return folder if (folder / workspace.STATE_FILE).is_file() else None


def record(lesson: int, exercise: str, outcome: str, folder: str | Path | None = None,
           now: datetime | None = None) -> Path | None:
    """Append one check's outcome to `folder/progress.jsonl` when `folder` (default: the working
    directory) is a workspace. Returns the file written, or None when it is not a workspace."""
    work = workspace_here(folder)
    if work is None:
        return None
    when = (now or datetime.now(timezone.utc)).astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    line = json.dumps({"lesson": int(lesson), "exercise": str(exercise), "outcome": str(outcome), "utc": when},
                      sort_keys=True).encode() + b"\n"
    path = work / PROGRESS_FILE
    fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        size = os.fstat(fd).st_size
        # A crash that cut the last line leaves no newline: start on a fresh line so that
        # only the cut record is lost, not this one as well.
        if size and os.pread(fd, 1, size - 1) != b"\n":
            line = b"\n" + line
        os.write(fd, line)
    finally:
        os.close(fd)
    return path


@dataclass
class Records:
    """What the progress file held: the readable records, and how many lines were not."""

    records: list[dict] = field(default_factory=list)
    skipped: int = 0
    problem: str | None = None          # why the file could not be read at all


def read_records(work: Path) -> Records:
    """Every well-formed record of `work/progress.jsonl`; a damaged line is counted and skipped."""
    path = work / PROGRESS_FILE
    if not path.exists():
        return Records()
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as err:
        return Records(problem=f"could not read {path} ({err.strerror or err})")
    out = Records()
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            ok = (isinstance(rec, dict) and isinstance(rec.get("lesson"), int)
                  and isinstance(rec.get("exercise"), str) and isinstance(rec.get("outcome"), str))
        except json.JSONDecodeError:
            ok = False
        if ok:
            out.records.append(rec)
        else:
            out.skipped += 1
    return out


def course_exercises() -> dict[int, list[str]]:
    """Lesson number -> its exercises in task order, from the check modules (interfuser_lite.checks)."""
    checks_dir = Path(__file__).resolve().parents[1] / "checks"
    lessons: dict[int, list[str]] = {}
    for path in sorted(checks_dir.glob("lesson[0-9][0-9].py")):
        lesson = importlib.import_module(f"interfuser_lite.checks.{path.stem}").lesson
        lessons[lesson.number] = [e.name for e in sorted(lesson.exercises.values(), key=lambda e: e.task)]
    return lessons


@dataclass
class LessonProgress:
    """One lesson's exercises by status; `title` is the lesson's notebook name in the workspace."""

    number: int
    title: str
    passed: list[str]
    attempted: list[str]
    not_started: list[str]

    @property
    def total(self) -> int:
        return len(self.passed) + len(self.attempted) + len(self.not_started)

    def line(self) -> str:
        def names(xs: list[str]) -> str:
            return f" ({', '.join(xs)})" if xs else ""
        return (f"{self.number:02d} {self.title}: passed {len(self.passed)} of {self.total}{names(self.passed)}; "
                f"attempted {len(self.attempted)}{names(self.attempted)}; "
                f"not started {len(self.not_started)}{names(self.not_started)}")


def summarize(records: Iterable[dict], exercises: dict[int, list[str]],
              titles: dict[int, str] | None = None) -> list[LessonProgress]:
    """Per lesson: passed (some check correct), attempted (checked, never correct), not started.

    A check that found the stub (not_attempted) is not an attempt. Records of exercises the
    course no longer has are ignored.
    """
    outcomes: dict[tuple[int, str], set[str]] = {}
    for rec in records:
        outcomes.setdefault((rec["lesson"], rec["exercise"]), set()).add(rec["outcome"])
    out = []
    for number, names in sorted(exercises.items()):
        passed, attempted, not_started = [], [], []
        for name in names:
            seen = outcomes.get((number, name), set())
            if "correct" in seen:
                passed.append(name)
            elif seen - set(NOT_STARTED_OUTCOMES):
                attempted.append(name)
            else:
                not_started.append(name)
        title = (titles or {}).get(number, f"lesson {number:02d}")
        out.append(LessonProgress(number, title, passed, attempted, not_started))
    return out


def _titles(work: Path) -> dict[int, str]:
    """Lesson number -> its name, from the notebooks in the workspace (`07_decoding.ipynb` -> 'decoding')."""
    titles = {}
    for nb in sorted(work.glob("[0-9][0-9]_*.ipynb")):
        if not nb.name.endswith(workspace.UPDATED_SUFFIX):
            titles[int(nb.name[:2])] = nb.stem[3:].replace("_", " ")
    return titles


def draw(lessons: list[LessonProgress], path: Path) -> Path:
    """One horizontal stacked bar per lesson (passed, attempted, not started), written atomically as PNG."""
    from matplotlib.figure import Figure  # no pyplot: never touches a notebook's current figure

    fig = Figure(figsize=(7.5, 0.32 * len(lessons) + 1.4), layout="constrained")
    ax = fig.add_subplot()
    rows = list(range(len(lessons)))[::-1]          # lesson 00 at the top
    left = [0] * len(lessons)
    for key, label, colour in (("passed", "passed", "#2e7d32"), ("attempted", "attempted, not yet correct", "#ef6c00"),
                               ("not_started", "not started", "#bdbdbd")):
        widths = [len(getattr(lp, key)) for lp in lessons]
        ax.barh(rows, widths, left=left, color=colour, label=label, height=0.7)
        left = [a + b for a, b in zip(left, widths)]
    ax.set_yticks(rows, [f"{lp.number:02d} {lp.title}" for lp in lessons])
    ax.set_xlabel("exercises")
    ax.set_xlim(0, max(left, default=1) + 0.2)
    ax.xaxis.get_major_locator().set_params(integer=True)
    done = sum(len(lp.passed) for lp in lessons)
    ax.set_title(f"Your progress: {done} of {sum(lp.total for lp in lessons)} exercises passed")
    fig.legend(loc="outside lower center", ncol=3, frameon=False)   # outside the axes: it covers no bar
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    return path


def report(work: str | Path | None = None, figure: bool = True) -> list[LessonProgress] | None:
    """Print the progress of the workspace `work` (default: the working directory) and draw its figure.

    Outside a workspace (the lesson run from lessons/, the tests) it prints one line saying so
    and returns None. Reads only `work/progress.jsonl` (and the names of work/'s notebooks);
    writes only `work/progress.png`.
    """
    folder = Path.cwd() if work is None else Path(work)
    here = workspace_here(folder)
    if here is None:
        print(f"no workspace here ({folder.resolve()} has no {workspace.STATE_FILE}): your progress is recorded "
              f"in work/, where `make lab` opens the lessons; run `make lab` and call this there")
        return None
    found = read_records(here)
    lessons = summarize(found.records, course_exercises(), _titles(here))
    if found.problem:
        print(f"{found.problem}: showing every exercise as not started")
    elif found.skipped:
        print(f"skipped {found.skipped} damaged line(s) of {here / PROGRESS_FILE}")
    for lp in lessons:
        print(lp.line())
    done, total = sum(len(lp.passed) for lp in lessons), sum(lp.total for lp in lessons)
    print(f"{done} of {total} exercises passed")
    if figure:
        print(f"figure: {draw(lessons, here / FIGURE_FILE)}")
    return lessons


def _cmd_progress(args: argparse.Namespace) -> int:
    work = Path(args.work)
    if workspace_here(work) is None:
        raise FileNotFoundError(f"{work} is not a workspace (no {workspace.STATE_FILE}); `make lab` or "
                                f"`python -m interfuser_lite course workspace` makes one")
    report(work, figure=not args.no_figure)
    return 0


def add_progress_command(course_sub) -> None:
    p = course_sub.add_parser(
        "progress", help="your progress: per lesson the exercises passed, attempted and not started",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Every check you run in a notebook of your workspace (work/) appends its outcome\n"
                    "(lesson, exercise, outcome, UTC time; no code, no values) to work/progress.jsonl.\n"
                    "This command reads that file and prints, per lesson, the exercises passed,\n"
                    "attempted (checked, not yet correct) and not started, and draws the summary in\n"
                    "work/progress.png. It reads nothing outside the workspace and sends nothing anywhere.",
        epilog="example:\n  python -m interfuser_lite course progress\n"
               "  python -m interfuser_lite course progress --work work --no-figure")
    p.add_argument("--work", default=str(workspace.WORK_DIR),
                   help=f"your workspace (default {workspace.WORK_DIR})")
    p.add_argument("--no-figure", action="store_true", help=f"print only; do not write {FIGURE_FILE}")
    p.set_defaults(func=_cmd_progress)
