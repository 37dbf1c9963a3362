"""Where the course's files live, in the clone: the one definition of the repository root that
the course machinery and the lessons read (lessons 10 and 11 find results/ from it)."""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
SOLUTIONS_DIR = REPO_ROOT / "solutions"   # the solved notebooks: the single source of the lessons
LESSONS_DIR = REPO_ROOT / "lessons"       # generated from solutions/ by `course build`
WORK_DIR = REPO_ROOT / "work"             # the learner's own copies (ignored by git)
