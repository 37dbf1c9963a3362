"""The learner's workspace: their own copy of the lessons, never overwritten.

`make lab` opens JupyterLab on `work/` (ignored by git), not on `lessons/`: `lessons/` stays
generated and in sync with `solutions/`, so `make test`, `course build` and `git pull`
never touch the learner's answers. Each start runs `sync_workspace`:

- a lesson with no copy in `work/` is copied there (a new lesson arrives with a pull);
- a copy the learner never changed (same sha256 as when it was copied) follows an
  updated lesson;
- a copy the learner changed is never written; when its lesson was updated meanwhile,
  the new version is put beside it as `NN_name.updated.ipynb`, for the learner to compare.

The sha256 of each copy as written is kept in `work/.workspace.json`. To start a lesson
over, delete your copy in `work/`: the next `make lab` brings a fresh one.
"""
from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from interfuser_lite import atomic
from interfuser_lite.course.paths import LESSONS_DIR, WORK_DIR

STATE_FILE = ".workspace.json"
UPDATED_SUFFIX = ".updated.ipynb"


@dataclass
class SyncReport:
    """What one sync did, by lesson file name."""

    copied: list[str] = field(default_factory=list)      # new in work/
    updated: list[str] = field(default_factory=list)     # unchanged by the learner, lesson updated
    kept: list[str] = field(default_factory=list)        # changed by the learner: left alone
    offered: list[str] = field(default_factory=list)     # kept, and the new version written beside it

    def lines(self, work_dir: Path) -> list[str]:
        out = [f"copied {n} to {work_dir}" for n in self.copied]
        out += [f"updated {n} (you had not changed it)" for n in self.updated]
        out += [f"kept your {n}; the updated lesson is beside it as {Path(n).stem}{UPDATED_SUFFIX}"
                for n in self.offered]
        return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def unreadable_notebooks(work_dir: Path) -> list[str]:
    """One line per notebook of work_dir that is not valid JSON (JupyterLab cannot open it): it is kept
    as it is, and the line says how to get a fresh copy."""
    out = []
    for path in sorted(work_dir.glob("[0-9]*.ipynb")):
        try:
            json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            out.append(f"your {path} is not a readable notebook ({err}); it is kept as it is: repair it, or move "
                       "it away and run this again for a fresh copy of the lesson")
    return out


def _load_state(work_dir: Path) -> dict:
    path = work_dir / STATE_FILE
    if not path.exists():
        return {"copies": {}}
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(state, dict) and isinstance(state.get("copies"), dict):
            return state
    except json.JSONDecodeError:
        pass
    # A damaged state file only costs updates: every existing copy is then treated as the learner's.
    return {"copies": {}}


def sync_workspace(lessons_dir: Path = LESSONS_DIR, work_dir: Path = WORK_DIR) -> SyncReport:
    """Bring work_dir up to date with lessons_dir without ever overwriting a learner's change."""
    if not lessons_dir.is_dir():
        raise FileNotFoundError(f"{lessons_dir}: no lessons to copy (run from the repository)")
    work_dir.mkdir(parents=True, exist_ok=True)
    state = _load_state(work_dir)
    copies: dict = state["copies"]
    report = SyncReport()
    for lesson in sorted(lessons_dir.glob("*.ipynb")):
        name, mine = lesson.name, work_dir / lesson.name
        lesson_hash = _sha256(lesson)
        if not mine.exists():
            atomic.copy_file(mine, lesson)
            copies[name] = lesson_hash
            report.copied.append(name)
            continue
        mine_hash = _sha256(mine)
        if mine_hash == lesson_hash:
            copies[name] = lesson_hash
            continue
        if copies.get(name) == mine_hash:          # untouched since we wrote it: follow the lesson
            atomic.copy_file(mine, lesson)
            copies[name] = lesson_hash
            report.updated.append(name)
            continue
        report.kept.append(name)                   # the learner's work: never written
        if copies.get(name) == lesson_hash:        # the lesson has not changed since their copy
            continue
        beside = work_dir / (lesson.stem + UPDATED_SUFFIX)
        if not beside.exists() or _sha256(beside) != lesson_hash:
            atomic.copy_file(beside, lesson)
            report.offered.append(name)
    atomic.write_text(work_dir / STATE_FILE, json.dumps(state, indent=1, sort_keys=True))
    return report


def _cmd_workspace(args: argparse.Namespace) -> int:
    work_dir = Path(args.work)
    report = sync_workspace(Path(args.lessons), work_dir)
    for line in report.lines(work_dir) + unreadable_notebooks(work_dir):
        print(line)
    print(f"your workspace: {work_dir} ({len(list(work_dir.glob('[0-9]*.ipynb')))} notebooks; "
          "delete a notebook there to start that lesson over)")
    return 0


def add_workspace_command(course_sub) -> None:
    w = course_sub.add_parser("workspace", help="copy new or updated lessons into your workspace (work/); "
                                                "never overwrites a notebook you changed")
    w.add_argument("--lessons", default=str(LESSONS_DIR), help=f"the generated lessons (default {LESSONS_DIR})")
    w.add_argument("--work", default=str(WORK_DIR), help=f"your workspace (default {WORK_DIR})")
    w.set_defaults(func=_cmd_workspace)
