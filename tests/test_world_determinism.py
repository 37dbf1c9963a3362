"""Same (town, route, seed) -> identical drive; another seed -> other traffic."""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.expert import ExpertAgent
from interfuser_lite.world.runner import run_route
from interfuser_lite.world.simulation import World


def test_same_seed_identical_metrics_and_trajectory():
    a = run_route("town02", "short-01", ExpertAgent(), seed=4, max_steps=500)
    b = run_route("town02", "short-01", ExpertAgent(), seed=4, max_steps=500)
    assert a.metrics == b.metrics
    assert np.array_equal(a.trajectory, b.trajectory)


def test_scene_identical_and_seed_changes_traffic():
    def snapshot(seed):
        w = World("town05", "short-02", seed=seed)
        for _ in range(60):
            w.step(ExpertAgent().run_step(type("O", (), {"scene": w.scene()})()))
        return [(a.actor_id, a.x, a.y, a.yaw_rad, a.speed_mps) for a in w.scene().actors]

    assert snapshot(1) == snapshot(1)
    assert snapshot(1) != snapshot(2)
