"""Benchmark: wall time of every course notebook, run top to bottom in a fresh kernel.

Target: each notebook well under a minute in fast mode (INTERFUSER_FAST=1), a few
minutes in full mode. Runs the notebooks one at a time (so the times do not include
waiting for the other kernel) and prints one JSON object: seconds per notebook, the
median and the maximum.
    python benchmarks/course_notebooks.py [--full]
"""
from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

from interfuser_lite.course import execute

REPO = Path(__file__).resolve().parents[1]


def main(fast: bool = True) -> dict:
    paths = sorted((REPO / "solutions").glob("*.ipynb")) + sorted((REPO / "lessons").glob("*.ipynb"))
    seconds = {}
    for path in paths:
        done = execute.execute([path], fast=fast, workers=1)[path]
        if done.error:
            raise SystemExit(f"{path} failed: {done.error}")
        seconds[f"{path.parent.name}/{path.name}"] = round(done.seconds, 1)
    return {"benchmark": "course_notebooks", "fast_mode": fast, "seconds": seconds,
            "median_s": round(statistics.median(seconds.values()), 1), "max_s": max(seconds.values()),
            "target": "each < 60 s in fast mode"}


if __name__ == "__main__":
    print(json.dumps(main(fast="--full" not in sys.argv)))
