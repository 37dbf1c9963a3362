"""The assertion every diagnosis test makes (tests/test_checks_lessonNN.py): the check fails the
wrong answer with the intended outcome and names the mistake on its "Likely mistake: ..." line.

Not a test file itself (pytest collects test_*.py only); the lesson test files import it.
"""
from __future__ import annotations

from interfuser_lite.checks._core import CheckResult

MARK = "\nLikely mistake: "


def assert_diagnosed(result: CheckResult, outcome: str, phrase: str) -> None:
    """result has `outcome` and exactly one "Likely mistake:" line, which contains `phrase`."""
    assert result.outcome == outcome, str(result)
    assert result.message.count(MARK) == 1, f"no (or more than one) 'Likely mistake:' line in:\n{result}"
    said = result.message.split(MARK, 1)[1]
    assert phrase in said, f"the likely mistake should say {phrase!r}:\n{result}"
