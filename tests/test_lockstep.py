"""Routes in lockstep, perception batched (interfuser_lite/lockstep.py, `evaluate --lockstep N`).

- One route in lockstep is `run_route` bit for bit (a batch of one is the batch-1 path).
- The model's outputs in batches of 8 agree with batch 1 within 1e-4 on 200 frames recorded from drives.
- The same group of routes twice gives identical metrics (determinism), in the routes' order.
- `evaluate --lockstep` keeps the job order and refuses what it cannot batch.
"""
from __future__ import annotations

import pytest
import torch

from interfuser_lite.driving.agent import InterFuserAgent
from interfuser_lite.evaluate import evaluate_routes, make_agent, sensor_rig_for
from interfuser_lite.lockstep import batched_outputs, run_routes_lockstep
from interfuser_lite.world.runner import run_route

STEPS = 120   # 6 simulated s: 60 perception steps a route
OUTPUTS = ("waypoints", "density", "traffic")


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _lockstep(routes, steps=STEPS, record=None):
    agents = [InterFuserAgent() for _ in routes]
    if record is not None:   # keep every model input the agents prepare
        for agent in agents:
            agent.model_inputs = _recorder(agent.model_inputs, record)
    return run_routes_lockstep("town05", routes, agents, [sensor_rig_for(a) for a in agents], "dusk",
                               max_steps=steps)


def _recorder(model_inputs, record):
    def recording(obs):
        batch, views = model_inputs(obs)
        record.append({k: v.clone() for k, v in batch.items()})
        return batch, views
    return recording


def test_one_route_in_lockstep_is_run_route_bit_for_bit():
    agent = InterFuserAgent()
    alone = run_route("town05", "short-03", agent, 0, "dusk", sensor_rig=sensor_rig_for(agent), max_steps=STEPS)
    (together,) = _lockstep([("short-03", 0)])
    assert together.metrics == alone.metrics
    assert (together.trajectory == alone.trajectory).all()


def test_batched_outputs_agree_with_batch_one_on_200_recorded_frames():
    frames: list[dict] = []
    _lockstep([("short-03", 0), ("short-05", 1), ("short-07", 2), ("short-01", 0)], steps=100, record=frames)
    assert len(frames) == 200
    model = InterFuserAgent().model
    for start in range(0, len(frames), 8):
        group = frames[start : start + 8]
        rows = batched_outputs(model, group)
        for batch, row in zip(group, rows):
            with torch.inference_mode():
                single = model(batch)
            for key in OUTPUTS:   # a batch reorders the kernels' sums: equal to float32 rounding
                torch.testing.assert_close(row[key], single[key], rtol=1e-4, atol=1e-4)


def test_the_same_group_twice_gives_identical_metrics_in_route_order():
    routes = [("short-03", 0), ("short-05", 0), ("short-02", 1)]
    first, second = _lockstep(routes), _lockstep(routes)
    assert [r.metrics for r in first] == [r.metrics for r in second]
    assert [(r.route, r.seed) for r in first] == routes


def test_evaluate_lockstep_keeps_the_job_order_and_refuses_what_it_cannot_batch():
    report = evaluate_routes("interfuser", "town05", "short-03,short-05,short-02", [0], weather="dusk",
                             max_steps=40, progress=False, lockstep=2, max_routes=3)
    assert [(r["route"], r["seed"]) for r in report["results"]] == [("short-03", 0), ("short-05", 0), ("short-02", 0)]
    for bad, agent in ((0, "interfuser"), (1.5, "interfuser"), (2, "oracle")):
        with pytest.raises(ValueError, match="--lockstep"):
            evaluate_routes(agent, "town05", "short-03", [0], max_steps=2, progress=False, lockstep=bad)
    with pytest.raises(ValueError, match="every agent needs a model"):
        agent = make_agent("oracle")
        run_routes_lockstep("town05", [("short-03", 0)], [agent], [None], max_steps=2)
