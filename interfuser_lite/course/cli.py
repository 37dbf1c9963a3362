"""The `course` command group: `course build`, `course workspace`, `course run`, `course progress`
(each registered by the module that does the work)."""
from __future__ import annotations

import argparse

from interfuser_lite.course.build import add_build_command
from interfuser_lite.course.execute import add_run_command
from interfuser_lite.course.progress import add_progress_command
from interfuser_lite.course.workspace import add_workspace_command

COURSE_HELP = """\
The course's notebooks: solutions/ is their single source, lessons/ is generated from it, and
work/ holds your own copies (`make lab` opens it), which no command overwrites.

examples:
  python -m interfuser_lite course build              # lessons/ from solutions/ (--check: is it stale?)
  python -m interfuser_lite course workspace          # copy new or updated lessons into work/
  python -m interfuser_lite course progress           # per lesson: exercises passed, attempted, not started
  python -m interfuser_lite course run lessons/01_*.ipynb   # execute notebooks in fresh kernels
"""



def add_commands(subparsers) -> None:
    course = subparsers.add_parser("course", help="build the course notebooks", description=COURSE_HELP,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    course_sub = course.add_subparsers(dest="course_command", metavar="SUBCOMMAND")
    add_build_command(course_sub)
    add_run_command(course_sub)
    add_workspace_command(course_sub)
    add_progress_command(course_sub)
    course.set_defaults(func=lambda args: (course.print_help(), 2)[1])
