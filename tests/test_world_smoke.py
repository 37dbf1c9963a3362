"""Stage smoke test: the public world API imports, a World steps and fills a Scene."""
from __future__ import annotations

import numpy as np

from interfuser_lite.world import (
    TEST_TOWNS,
    TOWNS,
    TRAIN_TOWNS,
    Control,
    ExpertAgent,
    Scene,
    World,
    route_names,
    run_route,
)


def test_public_names():
    assert len(TOWNS) >= 5 and TEST_TOWNS == ("town05",) and "town05" not in TRAIN_TOWNS
    assert len(route_names("town05", "short")) >= 10 and len(route_names("town05", "long")) >= 10


def test_scene_fields_filled():
    world = World("town05", "short-00", seed=0)
    for _ in range(20):
        world.step(Control(0.0, 0.5, 0.0))
    scene = world.scene()
    assert isinstance(scene, Scene)
    assert scene.t_s == 1.0 and scene.ego.speed_mps > 0
    assert len(scene.actors) > 20 and scene.lights and scene.static.road and scene.static.buildings
    assert scene.route_path.shape[1] == 2 and len(scene.route_path) > 100
    assert np.linalg.norm(scene.route_path[0] - scene.ego.xy) < 1.0
    assert scene.goal_points.ndim == 2 and len(scene.goal_points) >= 1
    assert scene.ego_traffic.light_distance_m > 0


def test_expert_short_route_runs_and_scores():
    r = run_route("town01", "short-08", ExpertAgent(), seed=0)
    assert r.metrics["end_reason"] is not None
    assert 0.0 <= r.DS <= 100.0 and r.RC > 50


def test_a_run_cut_by_max_steps_says_so():
    from interfuser_lite.world.expert import ExpertAgent
    from interfuser_lite.world.runner import STOPPED_AT_MAX_STEPS, run_route

    r = run_route("town05", "short-00", ExpertAgent(), seed=0, max_steps=20)
    assert r.metrics["end_reason"] == STOPPED_AT_MAX_STEPS and r.metrics["RC"] < 100
