"""The closed loop's speed-ups keep its results (issue 30; benchmarks/closed_loop.py measures them).

- The model's inference path (no autograd: the first decoder layer's queries computed once,
  `InterFuserLite.first_layer_queries`) gives the eager path's numbers bit for bit, on frames
  recorded from a drive, and recomputes the cache when a weight it depends on changes.
- A learned drive gives the route metrics of revision 848565e (before the speed-ups) exactly.
- The learned agents' factory gives OpenCV one thread per process, as torch: the sensors'
  pixels do not depend on the count.
- `compute_split.ComputeSplit` splits a drive's time into its categories and puts the timed
  functions back afterwards; benchmarks/closed_loop.py reports it per simulated second.
- benchmarks/inference_paths.py times the model's other inference paths and their output differences.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from interfuser_lite.compute_split import CATEGORIES, ComputeSplit
from interfuser_lite.driving.agent import InterFuserAgent
from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.evaluate import make_agent, sensor_rig_for
from interfuser_lite.model import PRESETS, InterFuserLite
from interfuser_lite.sensors import SensorRig
from interfuser_lite.world.runner import run_route

REPO = Path(__file__).resolve().parents[1]

STEPS = 160   # 8 simulated s of town05 short-03 (dusk, seed 0): 80 perception steps
# Measured at 848565e with torch.set_num_threads(1): run_route("town05", "short-03", InterFuserAgent(),
# 0, "dusk", sensor_rig=sensor_rig_for(agent), max_steps=160). The metres driven depend on every
# control of the drive, so a change anywhere in sensors -> model -> controller shows here.
BASELINE_848565E = {"DS": 8.809039232998078, "completed_m": 41.045303867403305, "driven_m": 40.99776222293588,
                    "outside_pct": 0.0, "end_reason": "max_steps"}


@pytest.fixture(scope="module")
def drive():
    """One capped learned drive on one thread: (metrics, the model's input batches, the split, agent)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    agent = InterFuserAgent()
    batches = []
    model_inputs = agent.model_inputs

    def recording(obs):
        batch, views = model_inputs(obs)
        batches.append({k: v.clone() for k, v in batch.items()})
        return batch, views

    agent.model_inputs = recording
    try:
        with ComputeSplit() as split:
            result = run_route("town05", "short-03", agent, 0, "dusk", sensor_rig=sensor_rig_for(agent),
                               max_steps=STEPS)
    finally:
        torch.set_num_threads(threads)
    return result.metrics, batches, split, agent


def test_route_metrics_identical_to_848565e(drive):
    metrics = drive[0]
    assert {k: metrics[k] for k in BASELINE_848565E} == BASELINE_848565E


def test_inference_path_equals_eager_on_recorded_frames(drive):
    """The agent's path (no_grad, cached first-layer queries) against the eager path with autograd on
    (which never uses the cache), at batch 1 on each recorded frame and on all of them as one batch."""
    _, batches, _, agent = drive
    model = agent.model
    assert len(batches) == STEPS // 2
    for batch in batches[:: max(1, len(batches) // 20)]:
        eager = model(batch)
        with torch.no_grad():
            fast = model(batch)
        for key in ("waypoints", "density", "traffic"):
            assert torch.equal(fast[key], eager[key].detach()), key
    whole = {k: torch.cat([b[k] for b in batches]) for k in batches[0]}
    with torch.inference_mode():
        batched = model(whole)
    for i in (0, len(batches) - 1):
        with torch.no_grad():
            single = model(batches[i])
        # a batch reorders the kernels' sums: the same numbers to float32 rounding
        for key in ("waypoints", "density", "traffic"):
            torch.testing.assert_close(batched[key][i : i + 1], single[key], rtol=1e-4, atol=1e-4)


def test_first_layer_queries_follow_the_weights():
    torch.manual_seed(0)
    model = InterFuserLite(PRESETS["lite"]).eval()
    cfg = model.cfg
    batch = {s: torch.randn(2, 3, cfg.input_size(s), cfg.input_size(s)) for s in cfg.sensors}
    batch["goal"] = torch.randn(2, 2)
    if cfg.goal_points == 2:
        batch["goal_next"] = torch.randn(2, 2)
    with torch.no_grad():
        before = model(batch)["density"]
        model.query_position.add_(0.5)          # an in-place update, as an optimiser step makes
        after = model(batch)["density"]
    assert not torch.equal(before, after), "the cached queries outlived a change of query_position"
    assert torch.equal(after, model(batch)["density"].detach())
    model.decoder.layers[0].self_attn.q_proj.weight.data.mul_(0.5)
    with torch.no_grad():
        assert torch.equal(model(batch)["density"], model(batch)["density"])
    assert torch.equal(model(batch)["density"].detach(), _no_grad(model, batch)["density"])


def _no_grad(model: InterFuserLite, batch: dict) -> dict:
    with torch.no_grad():
        return model(batch)


def test_compute_split_covers_the_drive_and_restores(drive):
    _, _, split, _ = drive
    assert list(split.cpu_s) == list(CATEGORIES) and not split.untimed
    for key in ("sensors", "preprocess", "model", "controller"):
        assert split.cpu_s[key] > 0, key
    assert split.cpu_s["model"] > split.cpu_s["controller"]
    assert "ms per simulated s" in split.text(sim_s=8.0)
    import interfuser_lite.sensors as sensors

    assert not hasattr(sensors.SensorRig.__call__, "__wrapped__"), "ComputeSplit left its timer in place"


def test_opencv_threads_follow_the_agent_and_keep_the_pixels():
    from interfuser_lite.world.simulation import World

    before, torch_before = cv2.getNumThreads(), torch.get_num_threads()
    try:
        cv2.setNumThreads(2)
        make_agent("interfuser", DrivingConfig(threads=1))
        assert cv2.getNumThreads() == 1
        scene = World("town05", "short-03", seed=0, weather="dusk").scene()
        one = SensorRig(seed=0)(scene)
        cv2.setNumThreads(2)
        two = SensorRig(seed=0)(scene)
        for key in one:
            assert np.array_equal(one[key], two[key]), key
    finally:
        cv2.setNumThreads(before)
        torch.set_num_threads(torch_before)


def test_closed_loop_benchmark_reports_throughput_and_split():
    """The benchmark end to end on a few steps of one route (its --against runs this same path per tree)."""
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "closed_loop.py"), "--routes", "short-03",
                          "--max-steps", "20", "--runs", "1"], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    here = json.loads(out.stdout)["here"]
    split = here["split_cpu_ms_per_sim_s"]
    assert set(split) == set(CATEGORIES) and not here["untimed"]
    assert here["sim_s_per_cpu_s"] > 0 and here["routes_per_core_hour"] > 0
    # the split adds up to the CPU time of the run: ms per simulated s x 1 simulated s (20 steps)
    assert sum(split.values()) / 1000 == pytest.approx(here["cpu_s"][0], rel=0.02)


def test_closed_loop_benchmark_refuses_bad_arguments():
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "closed_loop.py"), "--max-steps", "-1"],
                         capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 2 and "--max-steps must be >= 0" in out.stderr
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "closed_loop.py"), "--against", "no-such-rev"],
                         capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 2 and "not a git revision" in out.stderr


def test_inference_paths_benchmark_reports_each_path_and_its_agreement():
    """benchmarks/inference_paths.py (why a faster path through this model cannot give 2.5x): every
    path timed; the paths that keep float32 agree with eager to 1e-4, bf16 visibly does not."""
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "inference_paths.py"), "--frames", "3",
                          "--repeats", "4"], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    paths = json.loads(out.stdout)["paths"]
    assert set(paths) == {"eager", "frozen", "bf16", "batch8"}
    assert all(p["ms_per_frame"] > 0 for p in paths.values())
    for name in ("frozen", "batch8"):
        assert max(paths[name]["max_abs_diff"].values()) < 1e-4, (name, paths[name])
    assert max(paths["bf16"]["max_abs_diff"].values()) > 1e-3, paths["bf16"]
