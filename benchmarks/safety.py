"""Benchmark: the safety controller (safety_lp.py, safety_controller.py, agent.py).

Prints one JSON object (medians):
- the paper's LP: closed form vs cvxpy (DPP, built once, CLARABEL) time per solve (target
  >= 1000x), max |dv1| over the instances both solved (target <= 1e-6) and feasibility
  agreement (target 100 %) over 10,000 seeded random instances (cvxpy on all of them;
  INTERFUSER_FAST=1 uses 500);
- one controller step (decode + track + safe distances + LP + PID) on a busy ground-truth
  density map (target <= 2 ms);
- one InterFuserAgent perception step with the lite model (preprocessing + model + controller)
  on 2 threads (target <= 40 ms) and on 1 thread, random weights unless the pretrained
  checkpoint exists; the control-only steps between (20 Hz) reuse the last outputs.

    python benchmarks/safety.py
"""
from __future__ import annotations

import json
import time
from types import SimpleNamespace

import numpy as np

from interfuser_lite import fast_mode

N_INSTANCES = 500 if fast_mode() else 10_000


def instances(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) [v0, s1, s2]: speeds up to 8 m/s, distances with exact zeros (blocked) mixed in."""
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(0.0, 8.0, n)
    s1 = rng.uniform(0.0, 12.0, n) * (rng.random(n) > 0.1)
    s2 = rng.uniform(0.0, 20.0, n) * (rng.random(n) > 0.1)
    v0[: n // 20] = 0.0
    return np.column_stack([v0, s1, s2])


def bench_lp() -> dict:
    from interfuser_lite.driving.safety_lp import build_cvxpy, closed_form_batch, desired_speed

    inst = instances(N_INSTANCES)
    build_cvxpy()  # canonicalised once, outside the timing (as in the driving loop)
    rows = [tuple(map(float, r)) for r in inst]
    closed = [desired_speed(v0, s1, s2) for v0, s1, s2 in rows]
    # The closed form is ~1 us: time whole passes over the instances (a timer call per solve
    # would cost as much as the solve), median over passes.
    t_closed = []
    for _ in range(7):
        t0 = time.perf_counter()
        for v0, s1, s2 in rows:
            desired_speed(v0, s1, s2)
        t_closed.append((time.perf_counter() - t0) / len(rows))
    t_cvx, cvx = [], []
    for v0, s1, s2 in rows:
        t0 = time.perf_counter()
        cvx.append(desired_speed(v0, s1, s2, solver="cvxpy", cvxpy_solver="CLARABEL"))
        t_cvx.append(time.perf_counter() - t0)
    agree = np.array([a.feasible == b.feasible for a, b in zip(closed, cvx)])
    dv = [abs(a.v1 - b.v1) for a, b in zip(closed, cvx) if a.feasible and b.feasible]
    t0 = time.perf_counter()
    closed_form_batch(inst[:, 0], inst[:, 1], inst[:, 2])
    t_batch = (time.perf_counter() - t0) / len(inst)
    med_closed, med_cvx = float(np.median(t_closed)), float(np.median(t_cvx))
    return {
        "lp_instances": len(inst),
        "lp_infeasible_fraction": round(1 - np.mean([a.feasible for a in closed]), 3),
        "closed_form_us_per_solve": round(1e6 * med_closed, 3),
        "closed_form_batch_us_per_instance": round(1e6 * t_batch, 4),
        "cvxpy_dpp_us_per_solve": round(1e6 * med_cvx, 1),
        "speedup": round(med_cvx / med_closed, 1),
        "target_speedup": 1000.0,
        "max_abs_dv1": float(max(dv)) if dv else 0.0,
        "target_max_abs_dv1": 1e-6,
        "feasibility_agreement": float(agree.mean()),
    }


def busy_scene():
    """Ego at the origin with 8 actors in the density map's range (cars, a cyclist, pedestrians)."""
    from interfuser_lite.world.scene import ActorState

    ego = ActorState(0, "car", 0.0, 0.0, 0.0, 5.0, 4.5, 1.9, 1.5)
    actors = [
        ActorState(1, "car", 12.0, 0.2, 0.02, 4.0, 4.5, 1.9, 1.5),
        ActorState(2, "car", 6.0, 3.5, 0.0, 6.0, 4.5, 1.9, 1.5),
        ActorState(3, "car", 15.0, -3.6, 3.1, 5.0, 4.5, 1.9, 1.5),
        ActorState(4, "car", 3.0, -6.0, 0.0, 0.0, 4.5, 1.9, 1.5, parked=True),
        ActorState(5, "truck", 2.0, 7.5, 1.57, 2.0, 7.0, 2.4, 3.0),
        ActorState(6, "bicycle", 9.0, -1.9, 0.1, 3.0, 1.8, 0.6, 1.7),
        ActorState(7, "pedestrian", 14.0, 5.0, -1.5, 1.2, 0.5, 0.5, 1.7),
        ActorState(8, "pedestrian", 4.0, -4.5, 1.5, 1.0, 0.5, 0.5, 1.7),
    ]
    return SimpleNamespace(ego=ego, actors=actors)


def bench_controller(steps: int = 400) -> dict:
    from interfuser_lite.driving.safety_controller import SafetyController
    from interfuser_lite.labels import density_map

    dens = density_map(busy_scene())
    wp = np.stack([np.arange(2.0, 21.0, 2.0), 0.02 * np.arange(2.0, 21.0, 2.0) ** 1.5], axis=1)
    ctl = SafetyController("lp")
    times, n_det = [], 0
    for k in range(steps):
        t0 = time.perf_counter()
        ctl.step(dens, np.zeros(3), wp, np.array([0.1 * k, 0.0]), 0.0, 5.0, 0.05 * k, 0.05)
        times.append(time.perf_counter() - t0)
        n_det = len(ctl.last_record.detections)
    return {"controller_step_ms": round(1e3 * float(np.median(times)), 3), "controller_detections": n_det,
            "target_controller_step_ms": 2.0}


def bench_agent(steps: int = 30, threads: int = 2) -> dict:
    import torch

    from interfuser_lite.driving.agent import InterFuserAgent
    from interfuser_lite.driving.config import DrivingConfig
    from interfuser_lite.model import PRESETS, PRETRAINED_PATH, InterFuserLite
    from interfuser_lite.world.agent_api import Observation

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    pretrained = PRETRAINED_PATH.exists()
    agent = InterFuserAgent("model", DrivingConfig(checkpoint=str(PRETRAINED_PATH) if pretrained else None),
                            model=None if pretrained else InterFuserLite(PRESETS["lite"]))
    rng = np.random.default_rng(0)
    sensors = {k: rng.integers(0, 256, (300, 400, 3), dtype=np.uint8) for k in ("rgb_front", "rgb_left", "rgb_right")}
    sensors["lidar"] = np.column_stack([rng.uniform(-40, 40, (20000, 2)), rng.uniform(-0.5, 3, 20000),
                                        rng.uniform(0, 1, 20000)]).astype(np.float32)
    perception, control = [], []
    for k in range(2 * steps):
        obs = Observation(0.05 * k, 5.0, 0.0, np.array([0.25 * k, 0.0]), np.array([[60.0, 0.0]]), None, sensors)
        t0 = time.perf_counter()
        agent.run_step(obs)
        (perception if k % 2 == 0 else control).append(time.perf_counter() - t0)
    n = torch.get_num_threads()
    return {f"agent_perception_step_ms_{n}_threads": round(1e3 * float(np.median(perception[2:])), 2),
            f"agent_control_only_step_ms_{n}_threads": round(1e3 * float(np.median(control[2:])), 3),
            "agent_weights": "pretrained" if pretrained else "random (no checkpoint yet)"}


def main() -> dict:
    result = {"benchmark": "safety"}
    result.update(bench_lp())
    result.update(bench_controller())
    # 2 threads is the target's setting; on a 2-core machine shared with other work, OpenMP's
    # spinning threads can make it far slower than 1 thread, so both are reported.
    result.update(bench_agent(threads=1))
    result.update(bench_agent(threads=2))
    result["target_agent_step_ms"] = 40.0
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
