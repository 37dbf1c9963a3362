"""Benchmark: saved frames per second of data-set generation with 2 workers.

Target (issue 3): 20,000 frames in <= 15 min with 2 workers, i.e. >= 22.2 frames/s.
Generates a short training-style set (four train towns, train weathers, crops + labels,
no raw sensors) into a temporary folder, twice, and prints one JSON object with the
median rate. `--frames` / `--workers` / `--repeats` change the budget. Keep `--frames`
in the thousands: a run ends by cutting its last shard and throwing away the route runs
the workers started ahead (up to 2 x workers x 200 frames), which a short run pays for
with a large share of its time (600 frames: about 60 ms of CPU a frame instead of 38).

The machine's cores are often shared, so the wall-clock rate depends on the load; the
JSON also gives the CPU time per saved frame (all processes) and the rate that implies
with each worker on a core of its own (`frames_per_s_if_cores_free`).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time

from interfuser_lite import data

TARGET_FRAMES, TARGET_S = 20_000, 15 * 60


def _cpu_s() -> float:
    """CPU seconds of this process and its reaped children (the pool's workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    rates, cpu_per_frame = [], []
    for r in range(args.repeats):
        cfg = data.GenerateConfig(towns=["town01", "town02", "town03", "town04"],
                                  weathers=list(data.WEATHER_SPLITS["train"]), frames=args.frames, seed=r)
        with tempfile.TemporaryDirectory() as out:
            c0 = _cpu_s()
            t0 = time.perf_counter()
            m = data.generate(cfg, out, workers=args.workers, progress=False)
            rates.append(m["total_frames"] / (time.perf_counter() - t0))
            cpu_per_frame.append((_cpu_s() - c0) / m["total_frames"])
    rate = statistics.median(rates)
    cpu = statistics.median(cpu_per_frame)
    print(json.dumps({
        "benchmark": "generate", "frames": args.frames, "workers": args.workers, "repeats": args.repeats,
        "frames_per_s_median": round(rate, 2), "frames_per_s_all": [round(x, 2) for x in rates],
        "projected_min_for_20k": round(TARGET_FRAMES / rate / 60, 1),
        "cpu_ms_per_frame": round(1e3 * cpu, 1), "frames_per_s_if_cores_free": round(args.workers / cpu, 1),
        "load_average_1min": round(os.getloadavg()[0], 2), "cpu_count": os.cpu_count(),
        "target_frames_per_s": round(TARGET_FRAMES / TARGET_S, 1), "meets_target": rate >= TARGET_FRAMES / TARGET_S,
    }))


if __name__ == "__main__":
    main()
