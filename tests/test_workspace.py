"""The learner's work is never lost: the workspace sync (course/workspace.py) and `course build`'s
refusal to overwrite a lesson edited by hand (course/build.py)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from interfuser_lite.course import build, workspace

REPO = Path(__file__).resolve().parents[1]


def _filled_in(path: Path) -> None:
    """What a learner's save from Jupyter looks like: the stubs replaced, outputs, Jupyter's layout."""
    nb = json.loads(path.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            src = "".join(cell["source"])
            cell["source"] = src.replace("raise NotImplementedError(", "return None  # my answer (")
            cell["execution_count"] = 3
            cell["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["hello\n"]}]
    path.write_text(json.dumps(nb, indent=1))


@pytest.fixture()
def course(tmp_path):
    """A copy of solutions/ and lessons/ (two lessons) and an empty workspace."""
    sol, les = tmp_path / "solutions", tmp_path / "lessons"
    sol.mkdir()
    for nb in sorted((REPO / "solutions").glob("0[12]_*.ipynb")):
        shutil.copy(nb, sol / nb.name)
    build.build(sol, les)
    return sol, les, tmp_path / "work"


def test_first_start_copies_every_lesson(course):
    sol, les, work = course
    report = workspace.sync_workspace(les, work)
    names = sorted(p.name for p in les.glob("*.ipynb"))
    assert report.copied == names and sorted(p.name for p in work.glob("*.ipynb")) == names
    assert all((work / n).read_bytes() == (les / n).read_bytes() for n in names)
    assert workspace.sync_workspace(les, work).copied == []          # a second start changes nothing


def test_learners_answers_survive_updates_and_unchanged_copies_follow(course):
    sol, les, work = course
    workspace.sync_workspace(les, work)
    names = sorted(p.name for p in les.glob("*.ipynb"))
    mine, untouched = work / names[0], work / names[1]
    _filled_in(mine)
    answers = mine.read_bytes()
    quiet = workspace.sync_workspace(les, work)   # nothing changed in the course: nothing offered
    assert quiet.kept == [names[0]] and quiet.offered == [] and not list(work.glob("*" + workspace.UPDATED_SUFFIX))
    # The course is updated (a pull): both lessons change, and a new lesson arrives.
    for src in sol.glob("*.ipynb"):
        nb = json.loads(src.read_text())
        nb["cells"].append({"cell_type": "markdown", "metadata": {}, "source": "An update."})
        src.write_text(json.dumps(nb))
    shutil.copy(sol / names[0], sol / "99_new_lesson.ipynb")
    build.build(sol, les)
    report = workspace.sync_workspace(les, work)
    assert mine.read_bytes() == answers                                   # never written
    assert report.kept == [names[0]] and report.offered == [names[0]]
    assert (work / (Path(names[0]).stem + workspace.UPDATED_SUFFIX)).read_bytes() == (les / names[0]).read_bytes()
    assert report.updated == [names[1]] and untouched.read_bytes() == (les / names[1]).read_bytes()
    assert report.copied == ["99_new_lesson.ipynb"]
    # A damaged state file never costs the learner's work either.
    (work / workspace.STATE_FILE).write_text("{not json")
    workspace.sync_workspace(les, work)
    assert mine.read_bytes() == answers


def test_build_refuses_to_overwrite_a_lesson_edited_by_hand_and_backs_up_when_forced(course):
    sol, les, work = course
    lesson = sorted(les.glob("*.ipynb"))[0]
    _filled_in(lesson)
    answers = lesson.read_bytes()
    assert build.edited_by_hand(lesson)
    with pytest.raises(build.EditedLessonError, match=lesson.name) as err:
        build.build(sol, les)
    assert "--force" in str(err.value) and "work/" in str(err.value)
    assert lesson.read_bytes() == answers
    build.build(sol, les, force=True)
    assert lesson.with_name(lesson.name + ".bak").read_bytes() == answers
    assert not build.edited_by_hand(lesson) and build.stale(sol, les) == []


def test_a_generated_lesson_is_not_edited_by_hand():
    for lesson in sorted((REPO / "lessons").glob("*.ipynb")):
        assert not build.edited_by_hand(lesson), lesson.name


def test_workspace_cli(course, capsys):
    from interfuser_lite.__main__ import main

    sol, les, work = course
    assert main(["course", "workspace", "--lessons", str(les), "--work", str(work)]) == 0
    out = capsys.readouterr().out
    assert "copied" in out and str(work) in out and "start that lesson over" in out
