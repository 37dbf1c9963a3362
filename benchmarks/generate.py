"""Benchmark: saved frames per second of data-set generation with 2 workers.

Target (issue 3): 20,000 frames in <= 15 min with 2 workers, i.e. >= 22.2 frames/s.
Generates a short training-style set (four train towns, train weathers, crops + labels,
no raw sensors) into a temporary folder, twice, and prints one JSON object with the
median rate. `--frames` / `--workers` / `--repeats` change the budget.
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

from interfuser_lite import data

TARGET_FRAMES, TARGET_S = 20_000, 15 * 60


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    rates = []
    for r in range(args.repeats):
        cfg = data.GenerateConfig(towns=["town01", "town02", "town03", "town04"],
                                  weathers=list(data.WEATHER_SPLITS["train"]), frames=args.frames, seed=r)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            m = data.generate(cfg, out, workers=args.workers, progress=False)
            rates.append(m["total_frames"] / (time.perf_counter() - t0))
    rate = statistics.median(rates)
    print(json.dumps({
        "benchmark": "generate", "frames": args.frames, "workers": args.workers, "repeats": args.repeats,
        "frames_per_s_median": round(rate, 2), "frames_per_s_all": [round(x, 2) for x in rates],
        "projected_min_for_20k": round(TARGET_FRAMES / rate / 60, 1),
        "target_frames_per_s": round(TARGET_FRAMES / TARGET_S, 1), "meets_target": rate >= TARGET_FRAMES / TARGET_S,
    }))


if __name__ == "__main__":
    main()
