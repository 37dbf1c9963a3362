"""Build the learner's notebooks (`lessons/`) from the solved ones (`solutions/`).

`solutions/NN_name.ipynb` is the single source of lesson NN. In its code cells a
solution region is written between two marker lines:

    def point_cells(points, cell_m):
        \"\"\"The docstring stays in the lesson.\"\"\"
        ### BEGIN SOLUTION "points to cells"
        ...the reference answer...
        ### END SOLUTION

Tasks are numbered 1, 2, ... in the order their regions appear in the notebook, and
the quoted text is the task's title. The build replaces each region (markers
included) by one line at the marker's indentation:

        raise NotImplementedError("Lesson 01, task 1: points to cells")

so the function's signature and docstring, which sit outside the region, stay in the
lesson. `interfuser_lite.checks` reports a function that raises NotImplementedError as
"not attempted", which is why a lesson runs to the end before anything is filled in.

Both directories are written normalised, so the same source gives the same bytes:
outputs stripped, execution counts None, cell ids numbered, keys sorted, the
`python3` kernelspec, nbformat 4.5. `course build --check` changes nothing and exits
non-zero, naming each stale notebook, when either directory differs from what the
build would write.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from interfuser_lite import atomic
from interfuser_lite.course.paths import LESSONS_DIR, SOLUTIONS_DIR

NOTEBOOK_NAME = re.compile(r"^(\d\d)_[a-z0-9_]+\.ipynb$")
BEGIN = re.compile(r'^(?P<indent>[ \t]*)### BEGIN SOLUTION(?P<rest>.*)$')
END = re.compile(r"^[ \t]*### END SOLUTION[ \t]*$")
TITLE = re.compile(r'^[ \t]+"(?P<title>[^"]+)"[ \t]*$')

KERNELSPEC = {"display_name": "Python 3", "language": "python", "name": "python3"}
LANGUAGE_INFO = {"name": "python"}
KEPT_CELL_METADATA = ("tags",)  # everything else (collapsed, scrolled, execution) is noise


@dataclass(frozen=True)
class Task:
    """One solution region: its number in the lesson, its title and the cell it sits in."""

    lesson: int
    number: int
    title: str
    cell_index: int

    @property
    def stub(self) -> str:
        return f"Lesson {self.lesson:02d}, task {self.number}: {self.title}"


def lesson_number(path: Path) -> int:
    """`solutions/01_lidar_bev.ipynb` -> 1. Raises ValueError for a name off the pattern."""
    match = NOTEBOOK_NAME.match(path.name)
    if not match:
        raise ValueError(
            f"{path}: a lesson notebook is named NN_lower_case_name.ipynb (e.g. 01_lidar_bev.ipynb)"
        )
    return int(match.group(1))


def _source(cell: dict) -> str:
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else src


def _split_source(text: str) -> list[str]:
    # The nbformat convention (and what Jupyter writes): a list of lines with their newlines.
    return text.splitlines(keepends=True)


def find_tasks(nb: dict, lesson: int, where: str = "notebook") -> list[Task]:
    """The solution regions of a notebook, in order. Raises ValueError on malformed markers."""
    tasks: list[Task] = []
    for index, cell in enumerate(nb.get("cells", [])):
        open_title: str | None = None
        for lineno, line in enumerate(_source(cell).splitlines(), start=1):
            begin, end = BEGIN.match(line), END.match(line)
            if not (begin or end):
                if "### BEGIN SOLUTION" in line or "### END SOLUTION" in line:
                    raise ValueError(f"{where}, cell {index}, line {lineno}: a marker must stand alone on its line")
                continue
            if cell.get("cell_type") != "code":
                raise ValueError(f"{where}, cell {index}: solution markers belong in code cells only")
            if begin:
                if open_title is not None:
                    raise ValueError(f"{where}, cell {index}, line {lineno}: BEGIN SOLUTION inside another region")
                title = TITLE.match(begin.group("rest"))
                if not title:
                    raise ValueError(
                        f'{where}, cell {index}, line {lineno}: write the task title in quotes: '
                        f'### BEGIN SOLUTION "bin the points"'
                    )
                open_title = title.group("title")
                tasks.append(Task(lesson, len(tasks) + 1, open_title, index))
            else:
                if open_title is None:
                    raise ValueError(f"{where}, cell {index}, line {lineno}: END SOLUTION without a BEGIN")
                open_title = None
        if open_title is not None:
            raise ValueError(f'{where}, cell {index}: region "{open_title}" has no END SOLUTION')
    return tasks


def strip_solutions(source: str, tasks_by_title: list[Task]) -> str:
    """Replace each region of one cell's source by its NotImplementedError line."""
    out: list[str] = []
    pending = iter(tasks_by_title)
    inside = False
    for line in source.splitlines(keepends=True):
        begin = BEGIN.match(line.rstrip("\n"))
        if begin and not inside:
            task = next(pending)
            out.append(f'{begin.group("indent")}raise NotImplementedError("{task.stub}")\n')
            inside = True
        elif inside and END.match(line.rstrip("\n")):
            inside = False
        elif not inside:
            out.append(line)
    text = "".join(out)
    return text.rstrip("\n") if not source.endswith("\n") else text


def normalize(nb: dict) -> dict:
    """A clean copy: no outputs, execution_count None, numbered ids, python3 kernelspec."""
    if nb.get("nbformat") != 4:
        raise ValueError(f"expected an nbformat 4 notebook, got nbformat {nb.get('nbformat')!r}")
    cells = []
    for index, cell in enumerate(nb.get("cells", [])):
        kind = cell.get("cell_type")
        if kind not in ("code", "markdown", "raw"):
            raise ValueError(f"cell {index}: unknown cell_type {kind!r}")
        meta = {k: v for k, v in cell.get("metadata", {}).items() if k in KEPT_CELL_METADATA}
        clean = {"cell_type": kind, "id": f"cell-{index:03d}", "metadata": meta,
                 "source": _split_source(_source(cell))}
        if kind == "code":
            clean["execution_count"] = None
            clean["outputs"] = []
        cells.append(clean)
    return {
        "cells": cells,
        "metadata": {"kernelspec": dict(KERNELSPEC), "language_info": dict(LANGUAGE_INFO)},
        "nbformat": 4,
        "nbformat_minor": 5,
    }


def make_lesson(solution_nb: dict, lesson: int, where: str = "notebook") -> dict:
    """The learner's notebook: the normalised solution with every region stubbed."""
    nb = normalize(solution_nb)
    tasks = find_tasks(nb, lesson, where)
    for index, cell in enumerate(nb["cells"]):
        cell_tasks = [t for t in tasks if t.cell_index == index]
        if cell_tasks:
            cell["source"] = _split_source(strip_solutions(_source(cell), cell_tasks))
    return nb


def dumps(nb: dict) -> str:
    """Deterministic text: sorted keys, one-space indent (Jupyter's own), a final newline."""
    return json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def read_notebook(path: Path) -> dict:
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such notebook")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid notebook JSON ({err})") from err


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, text)


def planned_outputs(solutions_dir: Path = SOLUTIONS_DIR, lessons_dir: Path = LESSONS_DIR) -> dict[Path, str]:
    """Every file the build writes, with its text: normalised solutions and their lessons."""
    if not solutions_dir.is_dir():
        raise FileNotFoundError(f"{solutions_dir}: the solved notebooks live here (run from the repository)")
    plan: dict[Path, str] = {}
    for path in sorted(solutions_dir.glob("*.ipynb")):
        lesson = lesson_number(path)
        nb = read_notebook(path)
        plan[path] = dumps(normalize(nb))
        plan[lessons_dir / path.name] = dumps(make_lesson(nb, lesson, where=str(path)))
    return plan


def stale(solutions_dir: Path = SOLUTIONS_DIR, lessons_dir: Path = LESSONS_DIR) -> list[str]:
    """Human-readable reasons the committed notebooks differ from a fresh build ([] if none)."""
    plan = planned_outputs(solutions_dir, lessons_dir)
    reasons = []
    for path, text in plan.items():
        if not path.exists():
            reasons.append(f"{path}: missing")
        elif path.read_text(encoding="utf-8") != text:
            what = "not normalised (outputs or metadata left in)" if path.parent == solutions_dir else "out of date"
            reasons.append(f"{path}: {what}")
    for path in sorted(lessons_dir.glob("*.ipynb")):
        if path not in plan:
            reasons.append(f"{path}: has no source in {solutions_dir}")
    return reasons


def edited_by_hand(path: Path) -> bool:
    """True when a lesson file is not in the build's normalised form: someone saved it from
    Jupyter (outputs, execution counts, its own ids and layout) or edited it. The build never
    writes such a file without `force` (the learner works in `work/`, see course/workspace.py)."""
    text = path.read_text(encoding="utf-8")
    try:
        return dumps(normalize(json.loads(text))) != text
    except (ValueError, KeyError, TypeError):   # not a notebook at all: nothing of anyone's to keep
        return False


class EditedLessonError(RuntimeError):
    """`course build` would overwrite lessons that were edited by hand."""


def build(solutions_dir: Path = SOLUTIONS_DIR, lessons_dir: Path = LESSONS_DIR, force: bool = False) -> list[Path]:
    """Write normalised solutions and generated lessons; remove orphan lessons. Returns changed paths.

    A lesson edited by hand (`edited_by_hand`) is not overwritten or removed: EditedLessonError
    names them; with force=True each is first copied to NAME.ipynb.bak (then overwritten).
    """
    plan = planned_outputs(solutions_dir, lessons_dir)
    doomed = [path for path, text in plan.items()
              if path.parent == lessons_dir and path.exists() and path.read_text(encoding="utf-8") != text]
    doomed += [path for path in sorted(lessons_dir.glob("*.ipynb")) if path not in plan]
    edited = [path for path in doomed if edited_by_hand(path)]
    if edited and not force:
        raise EditedLessonError(
            "these lessons were edited by hand (saved from Jupyter?) and would be overwritten: "
            + ", ".join(str(p) for p in edited) + ". Your own work belongs in work/ (`make lab` copies the "
            "lessons there); to overwrite them anyway, keeping a .bak copy of each, run "
            "`python -m interfuser_lite course build --force`")
    for path in edited:
        shutil.copyfile(path, path.with_name(path.name + ".bak"))
    changed = []
    for path, text in plan.items():
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            write_atomic(path, text)
            changed.append(path)
    for path in sorted(lessons_dir.glob("*.ipynb")):
        if path not in plan:
            path.unlink()
            changed.append(path)
    return changed


def _cmd_build(args: argparse.Namespace) -> int:
    solutions_dir, lessons_dir = Path(args.solutions), Path(args.lessons)
    if args.check:
        reasons = stale(solutions_dir, lessons_dir)
        for reason in reasons:
            print(f"stale: {reason}", file=sys.stderr)
        if reasons:
            print("run `python -m interfuser_lite course build` and commit the result", file=sys.stderr)
            return 1
        print(f"lessons up to date ({len(list(solutions_dir.glob('*.ipynb')))} notebooks)")
        return 0
    try:
        changed = build(solutions_dir, lessons_dir, force=args.force)
    except EditedLessonError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    for path in changed:
        print(f"wrote {path}")
    print(f"{len(changed)} notebook(s) changed")
    return 0


def add_build_command(course_sub) -> None:
    """Register `course build` (solutions/ -> lessons/) under the `course` group (course/cli.py)."""
    b = course_sub.add_parser("build", help="generate lessons/ from solutions/ (the single source)")
    b.add_argument("--check", action="store_true", help="write nothing; exit 1 if lessons/ is stale")
    b.add_argument("--solutions", default=str(SOLUTIONS_DIR), help="the solved notebooks (source)")
    b.add_argument("--lessons", default=str(LESSONS_DIR), help="where the generated lessons go")
    b.add_argument("--force", action="store_true",
                   help="also overwrite lessons edited by hand, keeping a NAME.ipynb.bak copy of each")
    b.set_defaults(func=_cmd_build)
