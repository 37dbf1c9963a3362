"""The exercise-check framework: `check.X(fn)`, `hint.X(n)`, `solution.X()`.

After Kaggle's learntools, with the lessons they teach: a check tells "not attempted"
from "wrong", says where an answer is wrong and by how much without printing the
expected answer, names the likely mistake when the answer matches a known wrong
variant, and is itself tested (tests/test_checks.py).

A lesson module (`checks/lesson01.py`, ...) makes one `Lesson` and registers a body
per exercise:

    lesson = Lesson(1)

    @lesson.exercise("point_cells", task=1, hints=[...], success="...")
    def _(fn):
        got = call(fn, points, cell_m=0.25)              # runs the learner's code
        expect_array(got, reference(points), "point_cells(points)", atol=0)

    check, hint, solution = lesson.check, lesson.hint, lesson.solution

A body raises `CheckFailure` (the helpers below do) or returns; the runner turns that
into a `CheckResult`. Checks only see what the learner passes in: they never read
notebook globals. Run in the learner's workspace, a check also appends its outcome to
work/progress.jsonl (interfuser_lite.course.progress); `hint.X(n)` with an n it does not
have prints one line saying which hints exist (tests/test_help.py takes the learner's path).
"""
from __future__ import annotations

import contextlib
import html
import inspect
import numbers
import re
import sysconfig
import threading
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

OUTCOMES = ("not_attempted", "crashed", "wrong_type", "wrong_shape", "wrong_dtype",
            "wrong_values", "timeout", "correct")
DEFAULT_TIME_LIMIT_S = 20.0  # [s] per call of the learner's function, generous for a 2-core laptop

_PACKAGE_DIR = Path(__file__).resolve().parents[1]          # interfuser_lite/
_LIBRARY_DIRS = tuple(
    str(Path(p).resolve()) for p in {sysconfig.get_paths()["stdlib"], sysconfig.get_paths()["purelib"],
                                     sysconfig.get_paths()["platlib"]}
)

_STYLE = {  # outcome -> (border colour, background, symbol)
    "correct": ("#2e7d32", "#e8f5e9", "&#10004;"),
    "not_attempted": ("#757575", "#f5f5f5", "&#9998;"),
}
_FAILED_STYLE = ("#c62828", "#ffebee", "&#10008;")


@dataclass
class CheckResult:
    """What one check found. `outcome` is one of OUTCOMES; `message` is for the learner."""

    name: str
    outcome: str
    message: str

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {self.outcome!r}")

    @property
    def passed(self) -> bool:
        return self.outcome == "correct"

    @property
    def marker(self) -> str:
        """One greppable line; the notebook tests read it from each check's output."""
        return f"[check] {self.name}: {self.outcome}"

    def __str__(self) -> str:
        return f"{self.marker}\n{self.message}"

    __repr__ = __str__  # the text/plain of a displayed result carries the marker

    def _title(self) -> str:
        return {"correct": "Correct", "not_attempted": "Not attempted yet", "crashed": "Your code crashed",
                "timeout": "Too slow", "wrong_type": "Wrong type", "wrong_shape": "Wrong shape",
                "wrong_dtype": "Wrong dtype", "wrong_values": "Wrong values"}[self.outcome]

    def _repr_markdown_(self) -> str:
        body = self.message.replace("\n", "  \n")
        return f"**{self._title()}** (`{self.name}`): {body}\n\n<!-- {self.marker} -->"

    def _repr_html_(self) -> str:
        border, background, symbol = _STYLE.get(self.outcome, _FAILED_STYLE)
        lines = html.escape(self.message).split("\n")
        # A traceback keeps its layout; prose wraps.
        text = "<pre style='margin:4px 0;white-space:pre-wrap'>" + "\n".join(lines) + "</pre>" \
            if self.outcome == "crashed" else "<br>".join(lines)
        return (
            f"<div style='border-left:6px solid {border};background:{background};color:#212121;"
            f"padding:8px 12px;margin:4px 0;font-family:sans-serif'>"
            f"<b>{symbol} {self._title()}</b> <code>{html.escape(self.name)}</code><br>{text}"
            f"<!-- {html.escape(self.marker)} --></div>"
        )


class CheckFailure(Exception):
    """Raised inside a check body to end it with a given outcome."""

    def __init__(self, outcome: str, message: str):
        super().__init__(message)
        self.outcome, self.message = outcome, message


# ---------------------------------------------------------------- calling the learner's code
def _is_learner_frame(filename: str) -> bool:
    path = str(Path(filename).resolve()) if not filename.startswith("<") else filename
    if path.startswith(str(_PACKAGE_DIR)):
        return False
    return not any(path.startswith(d) for d in _LIBRARY_DIRS)


def short_traceback(err: BaseException, max_frames: int = 4) -> str:
    """The learner's frames only (not the checker's, numpy's or the stdlib's), then the error."""
    frames = [f for f in traceback.extract_tb(err.__traceback__) if _is_learner_frame(f.filename)]
    lines = traceback.format_list(frames[-max_frames:]) if frames else []
    lines += traceback.format_exception_only(type(err), err)
    return "".join(lines).rstrip()


def call(fn: Callable, *args: Any, time_limit_s: float = DEFAULT_TIME_LIMIT_S,
         what: str | None = None, quiet_numpy: bool = False, **kwargs: Any) -> Any:
    """Run the learner's fn(*args, **kwargs) in a thread with a time limit.

    NotImplementedError -> not_attempted; any other exception -> crashed with the
    learner's short traceback; running past time_limit_s -> timeout. Array
    arguments are copied, so a function that writes into its input cannot corrupt
    the next case. quiet_numpy: silence numpy's divide/invalid warnings inside the call,
    for cases that divide by zero on purpose (a point at the lens); the check judges the
    values, a warning printed above "Correct" would only confuse.
    """
    name = what or f"{getattr(fn, '__name__', 'your function')}(...)"
    args = tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)
    kwargs = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in kwargs.items()}
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            if quiet_numpy:   # np.errstate is per thread: it must be set in the learner's thread
                with np.errstate(divide="ignore", invalid="ignore"):
                    box["value"] = fn(*args, **kwargs)
            else:
                box["value"] = fn(*args, **kwargs)
        except BaseException as err:  # noqa: BLE001 - every learner error is reported, not raised
            box["error"] = err

    thread = threading.Thread(target=target, name="learner-call", daemon=True)
    thread.start()
    thread.join(time_limit_s)
    if thread.is_alive():
        raise CheckFailure("timeout", f"{name} ran for more than {time_limit_s:g} s on a small case "
                                      f"(a Python loop over every point? numpy can do it in one call). If it "
                                      f"never ends, it keeps running in the background: restart the kernel.")
    if "error" in box:
        err = box["error"]
        if isinstance(err, NotImplementedError):
            said = f" ({err})" if str(err) else ""
            raise CheckFailure("not_attempted", f"{name} still raises NotImplementedError{said}: "
                                                f"replace the `raise` line with your code, then run the check again.")
        raise CheckFailure("crashed", f"{name} raised an error:\n{short_traceback(err)}")
    return box["value"]


# ---------------------------------------------------------------- comparing answers
@dataclass
class Diagnosis:
    """A known wrong answer: `variant` (the array that mistake gives) or `predicate(got)`."""

    message: str
    variant: np.ndarray | None = None
    predicate: Callable[[np.ndarray], bool] | None = None
    atol: float = 1e-5

    def matches(self, got: np.ndarray) -> bool:
        if self.predicate is not None:
            try:
                return bool(self.predicate(got))
            except Exception:  # noqa: BLE001 - a diagnosis that cannot apply just does not match
                return False
        if self.variant is None or np.shape(got) != np.shape(self.variant):
            return False
        try:
            return bool(np.allclose(np.asarray(got, dtype=np.float64), self.variant, atol=self.atol, rtol=0,
                                       equal_nan=True))
        except (TypeError, ValueError):
            return False


def _diagnose(got: Any, diagnoses: Sequence[Diagnosis]) -> str:
    for d in diagnoses:
        if d.matches(got):
            return f"\nLikely mistake: {d.message}"
    return ""


@contextlib.contextmanager
def crash_diagnoses(*rules: tuple[str, str]) -> Iterator[None]:
    """Name the likely mistake behind a crash: inside the block, a `crashed` CheckFailure whose
    message (the learner's frames and the error line) matches the regex of a rule (regex, message)
    gets "Likely mistake: message" appended; the first rule that matches wins.

    Some mistakes never return a value to compare: a forgotten transpose that breaks a broadcast,
    an index past the grid, a `.view` of a transposed tensor.
    """
    try:
        yield
    except CheckFailure as failure:
        if failure.outcome != "crashed" or "\nLikely mistake: " in failure.message:
            raise
        for pattern, message in rules:
            if re.search(pattern, failure.message):
                raise CheckFailure("crashed", f"{failure.message}\nLikely mistake: {message}") from None
        raise


_TYPE_NAMES = {"ndarray": "numpy array", "int": "integer", "float": "float", "bool": "bool", "NoneType": "None"}


def _a(type_name: str) -> str:
    """'a numpy array', 'an integer', 'None': a type named for a sentence."""
    name = _TYPE_NAMES.get(type_name, type_name)
    if name == "None":
        return name
    return ("an " if name[0].lower() in "aeiou" else "a ") + name


def expect_type(got: Any, types: type | tuple[type, ...], what: str, hint: str = "") -> None:
    if not isinstance(got, types):
        names = " or ".join(_a(t.__name__) for t in (types if isinstance(types, tuple) else (types,)))
        extra = " (did you forget a `return`?)" if got is None else ""
        raise CheckFailure("wrong_type", f"{what} should be {names}, got {_a(type(got).__name__)}{extra}. "
                                         f"{hint}".rstrip())


def _locate(bad: np.ndarray, got: np.ndarray, axes: Sequence[str] | None) -> str:
    names = list(axes) if axes is not None and len(axes) == bad.ndim else [f"axis {i}" for i in range(bad.ndim)]
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    where = ", ".join(f"{n} {i}" for n, i in zip(names, first))
    text = f"first wrong entry at {where} (you have {got[first]:.4g})"
    if bad.ndim >= 2:
        per = bad.reshape(bad.shape[0], -1).mean(axis=1)
        wrong = [i for i in range(bad.shape[0]) if per[i] > 0]
        if len(wrong) <= 8:
            text += f"; {names[0]}s with wrong entries: {', '.join(map(str, wrong))}"
    return text


def expect_array(got: Any, expected: np.ndarray, what: str, *, atol: float, rtol: float = 0.0,
                 dtype: str | np.dtype | None = None, axes: Sequence[str] | None = None,
                 diagnoses: Sequence[Diagnosis] = ()) -> None:
    """Compare the learner's array with the reference, never revealing the reference.

    dtype: None (any numeric), a kind ("f" float, "i" integer, "b" bool) or an exact dtype.
    axes: names of the axes, used to say where values are wrong ("channel", "row", ...).
    """
    expected = np.asarray(expected)
    if not isinstance(got, np.ndarray):
        hint = "Convert with np.asarray(...)." if isinstance(got, (list, tuple)) else ""
        if type(got).__module__.startswith("torch"):
            hint = "This lesson works in numpy: return a numpy array (tensor.numpy())."
        expect_type(got, np.ndarray, what, hint)
    if got.shape != expected.shape:
        raise CheckFailure("wrong_shape", f"{what} should have shape {expected.shape}, got {got.shape}."
                           + _diagnose(got, diagnoses))
    if dtype is not None:
        kinds = {"f": ("f", "a float dtype"), "i": ("iu", "an integer dtype"), "b": ("b", "dtype bool")}
        if dtype in kinds:
            ok, want = got.dtype.kind in kinds[dtype][0], kinds[dtype][1]
        else:
            ok, want = got.dtype == np.dtype(dtype), f"dtype {np.dtype(dtype)}"
        if not ok:
            raise CheckFailure("wrong_dtype", f"{what} should have {want}, got {got.dtype}."
                               + _diagnose(got, diagnoses))
    if got.dtype.kind not in "biuf":
        raise CheckFailure("wrong_dtype", f"{what} should hold numbers, got dtype {got.dtype}.")
    g = got.astype(np.float64)
    e = expected.astype(np.float64)
    if not np.all(np.isfinite(g[np.isfinite(e)])):
        raise CheckFailure("wrong_values", f"{what} contains NaN or inf where a finite value belongs"
                           f" (a division by zero?)." + _diagnose(got, diagnoses))
    bad = ~np.isclose(g, e, atol=atol, rtol=rtol, equal_nan=True)
    if bad.any():
        diff = np.abs(g - e)[bad]
        diff = diff[np.isfinite(diff)]
        size = f"largest error {diff.max():.3g}" if diff.size else "numbers where NaN belongs"
        raise CheckFailure(
            "wrong_values",
            f"{what}: {int(bad.sum())} of {bad.size} values ({bad.mean():.1%}) are off by more than the "
            f"tolerance {atol:g} ({size}); {_locate(bad, got, axes)}."
            + _diagnose(got, diagnoses),
        )


def expect(condition: bool, outcome: str, message: str) -> None:
    """An invariant: raise CheckFailure(outcome, message) unless condition holds."""
    if not condition:
        raise CheckFailure(outcome, message)


# ---------------------------------------------------------------- lessons and their namespaces
def _record_progress(lesson: int, exercise: str, outcome: str) -> None:
    """Append the outcome to the learner's progress file when the kernel runs in their workspace.

    Never raises: a broken progress file, a full disk or a read-only folder must not cost the
    learner their check result (interfuser_lite.course.progress.record says where and what).
    """
    try:
        from interfuser_lite.course import progress

        progress.record(lesson, exercise, outcome)
    except Exception:  # noqa: BLE001 - progress is a convenience; the check's answer is what matters
        pass


@dataclass
class Exercise:
    name: str
    lesson: int
    task: int
    body: Callable[[Callable], str | None]
    hints: list[str]
    success: str
    reference: Callable | None = None

    def run(self, fn: Any) -> CheckResult:
        """Check the learner's fn; in the learner's workspace, also record the outcome (course/progress.py)."""
        result = self._judge(fn)
        _record_progress(self.lesson, self.name, result.outcome)
        return result

    def _judge(self, fn: Any) -> CheckResult:
        if not callable(fn):
            return CheckResult(self.name, "wrong_type",
                               f"check.{self.name} wants your function itself, e.g. check.{self.name}({self.name}) "
                               f"(no parentheses after the name); got a {type(fn).__name__}.")
        try:
            extra = self.body(fn)
        except CheckFailure as failure:
            return CheckResult(self.name, failure.outcome, failure.message)
        except Exception as err:  # noqa: BLE001 - the learner's value broke a comparison
            return CheckResult(self.name, "crashed",
                               f"checking your answer failed (is it the right kind of value?):\n"
                               f"{''.join(traceback.format_exception_only(type(err), err)).strip()}")
        return CheckResult(self.name, "correct", self.success + (f" {extra}" if extra else ""))

    def show_hint(self, n: Any = 1) -> None:
        """Print hint n (1-based). Any other n prints one line saying which hints exist, never a traceback."""
        count = len(self.hints)
        # bool is an int to Python, but hint.X(True) is a slip, not a hint number.
        whole = isinstance(n, numbers.Integral) and not isinstance(n, bool)
        if not whole or not 1 <= n <= count:
            asked = int(n) if whole else repr(n)
            print(f"{self.name} has hints 1 to {count}; you asked for hint {asked}: try hint.{self.name}(1)")
            return
        n = int(n)
        last = f" (the last one; solution.{self.name}() shows the solved cell)" if n == count else ""
        print(f"Hint {n} of {count} for {self.name}{last}: {self.hints[n - 1]}")

    def solution_source(self) -> str:
        """The solved cell from solutions/NN_*.ipynb (markers removed), else the reference's source."""
        from interfuser_lite.course import build
        from interfuser_lite.course.paths import SOLUTIONS_DIR

        for path in sorted(SOLUTIONS_DIR.glob(f"{self.lesson:02d}_*.ipynb")):
            nb = build.read_notebook(path)
            for task in build.find_tasks(nb, self.lesson, str(path)):
                if task.number == self.task:
                    src = "".join(nb["cells"][task.cell_index]["source"])
                    keep = [ln for ln in src.splitlines() if not (build.BEGIN.match(ln) or build.END.match(ln))]
                    return "\n".join(keep)
        if self.reference is not None:
            return inspect.getsource(self.reference)
        raise FileNotFoundError(f"no solution found for lesson {self.lesson:02d} task {self.task} "
                                f"(looked in {SOLUTIONS_DIR})")


class _Namespace:
    """`check.X`, `hint.X`, `solution.X`: attribute access over one lesson's exercises."""

    def __init__(self, kind: str, lesson: "Lesson"):
        self._kind, self._lesson = kind, lesson

    def __getattr__(self, name: str) -> Callable:
        exercises = self.__dict__["_lesson"].exercises
        if name not in exercises:
            raise AttributeError(f"lesson {self._lesson.number:02d} has no exercise {name!r}; "
                                 f"its exercises are: {', '.join(exercises)}")
        ex = exercises[name]
        if self._kind == "check":
            return ex.run
        if self._kind == "hint":
            return ex.show_hint

        def show_solution() -> None:
            print(ex.solution_source())
        return show_solution

    def __dir__(self) -> list[str]:
        return list(self._lesson.exercises)

    def __repr__(self) -> str:
        return f"<{self._kind} for lesson {self._lesson.number:02d}: {', '.join(self._lesson.exercises)}>"


@dataclass
class Lesson:
    """One lesson's exercises; `check`, `hint` and `solution` are its three namespaces."""

    number: int
    exercises: dict[str, Exercise] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.check = _Namespace("check", self)
        self.hint = _Namespace("hint", self)
        self.solution = _Namespace("solution", self)

    def exercise(self, name: str, *, task: int, hints: list[str], success: str,
                 reference: Callable | None = None) -> Callable:
        if not hints:
            raise ValueError(f"exercise {name!r} needs at least one hint")

        def register(body: Callable) -> Callable:
            if name in self.exercises:
                raise ValueError(f"exercise {name!r} registered twice in lesson {self.number:02d}")
            self.exercises[name] = Exercise(name, self.number, task, body, list(hints), success, reference)
            return body
        return register


__all__ = ["OUTCOMES", "CheckResult", "CheckFailure", "Diagnosis", "Lesson", "Exercise",
           "call", "crash_diagnoses", "expect", "expect_array", "expect_type", "short_traceback"]
