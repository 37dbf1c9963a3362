"""Benchmark: our BEV histogram (np.bincount) against an np.histogramdd formulation.

Same 100k-point cloud, same grid; checks the outputs are identical and prints one JSON
object with both medians [ms] and the speed-up (target >= 5x).
    python benchmarks/bev.py
"""
from __future__ import annotations

import json
import time

import numpy as np

from interfuser_lite.bev import bev_histogram, bev_histogram_reference

N_POINTS = 100_000
REPEATS = 30


def median_ms(fn, *args) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> dict:
    rng = np.random.default_rng(0)
    # A cloud with ~40% of its points on the grid (a LiDAR sweep puts about that share in
    # the 28 m x 28 m area ahead), mostly near the ground.
    points = np.stack([rng.uniform(-10, 40, N_POINTS), rng.uniform(-20, 20, N_POINTS),
                       rng.exponential(0.4, N_POINTS), rng.uniform(0, 1, N_POINTS)], 1).astype(np.float32)
    ours, ref = bev_histogram(points), bev_histogram_reference(points)
    identical = bool(np.array_equal(ours, ref))
    t_ours, t_ref = median_ms(bev_histogram, points), median_ms(bev_histogram_reference, points)
    result = {"benchmark": "bev", "points": N_POINTS, "grid": list(ours.shape), "identical": identical,
              "ours_ms": round(t_ours, 3), "histogramdd_ms": round(t_ref, 3),
              "speedup": round(t_ref / t_ours, 2), "target_speedup": 5.0}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
