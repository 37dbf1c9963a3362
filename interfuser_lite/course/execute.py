"""Run course notebooks top to bottom in fresh kernels and read back their check results.

Used by tests/test_notebooks.py and by `python -m interfuser_lite course run`. Every
check displays a `CheckResult` whose text/plain begins with a marker line
`[check] NAME: OUTCOME` (see `interfuser_lite.checks._core`); `check_results` reads those
lines back from the executed notebook, and `check_calls` counts the cells that call a
check, so a test can tell "every check reported" from "some check printed nothing".
"""
from __future__ import annotations

import asyncio
import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

MARKER = re.compile(r"^\[check\] (?P<name>\w+): (?P<outcome>\w+)", re.MULTILINE)
CHECK_CALL = re.compile(r"^check\.\w+\(", re.MULTILINE)


@dataclass
class Executed:
    """One executed notebook: the notebook with outputs, the error if a cell failed, seconds."""

    path: Path
    nb: dict | None
    error: str | None
    seconds: float


def _outputs_text(nb: dict) -> list[str]:
    texts = []
    for cell in nb.get("cells", []):
        for out in cell.get("outputs", []):
            if out.get("output_type") in ("execute_result", "display_data"):
                plain = out.get("data", {}).get("text/plain", "")
                texts.append("".join(plain) if isinstance(plain, list) else plain)
            elif out.get("output_type") == "stream":
                text = out.get("text", "")
                texts.append("".join(text) if isinstance(text, list) else text)
    return texts


def check_results(nb: dict) -> list[tuple[str, str]]:
    """(name, outcome) for every check result displayed or printed in the executed notebook."""
    return [(m["name"], m["outcome"]) for text in _outputs_text(nb) for m in MARKER.finditer(text)]


def check_calls(nb: dict) -> int:
    """How many lines in code cells start with a `check.X(` call."""
    return sum(len(CHECK_CALL.findall("".join(c["source"]) if isinstance(c["source"], list) else c["source"]))
               for c in nb.get("cells", []) if c.get("cell_type") == "code")


async def _run_one(path: Path, fast: bool, cell_timeout_s: float, sem: asyncio.Semaphore) -> Executed:
    import nbformat
    from nbclient import NotebookClient

    async with sem:
        start = time.perf_counter()
        nb = nbformat.reads(path.read_text(encoding="utf-8"), as_version=4)
        env = dict(os.environ, INTERFUSER_FAST="1" if fast else "0", MPLBACKEND="module://matplotlib_inline.backend_inline")
        client = NotebookClient(nb, kernel_name="python3", timeout=cell_timeout_s,
                                resources={"metadata": {"path": str(path.parent)}})
        error = None
        try:
            # The kernel process inherits the environment given to its manager.
            await client.async_execute(env=env)
        except Exception as err:  # noqa: BLE001 - reported per notebook by the caller
            error = f"{type(err).__name__}: {err}"
        return Executed(path, json.loads(nbformat.writes(nb)), error, time.perf_counter() - start)


def execute(paths: list[Path], fast: bool = True, workers: int = 2,
            cell_timeout_s: float = 180.0) -> dict[Path, Executed]:
    """Execute notebooks concurrently (workers kernels at a time); never raises for a failing cell."""
    async def run_all() -> list[Executed]:
        sem = asyncio.Semaphore(max(1, workers))
        return await asyncio.gather(*[_run_one(Path(p), fast, cell_timeout_s, sem) for p in paths])

    return {e.path: e for e in asyncio.run(run_all())}


def summary(executed: Executed) -> str:
    if executed.error:
        return f"{executed.path}: FAILED after {executed.seconds:.1f} s\n{executed.error}"
    results = check_results(executed.nb)
    counts: dict[str, int] = {}
    for _, outcome in results:
        counts[outcome] = counts.get(outcome, 0) + 1
    return f"{executed.path}: ran in {executed.seconds:.1f} s; checks: {counts or 'none'}"


def _cmd_run(args) -> int:
    paths = [Path(p) for p in args.notebooks]
    for p in paths:
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such notebook")
    done = execute(paths, fast=args.fast, workers=args.workers)
    for e in done.values():
        print(summary(e))
    return 1 if any(e.error for e in done.values()) else 0


def add_run_command(course_sub) -> None:
    r = course_sub.add_parser("run", help="execute notebooks top to bottom in fresh kernels")
    r.add_argument("notebooks", nargs="+", help="paths of .ipynb files")
    r.add_argument("--fast", action="store_true", help="set INTERFUSER_FAST=1 in the kernels")
    r.add_argument("--workers", type=int, default=2, help="kernels at a time")
    r.set_defaults(func=_cmd_run)

