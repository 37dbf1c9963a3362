"""Labels from crafted scenes: density map ground truth, waypoints, goal, traffic."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from interfuser_lite import labels
from interfuser_lite.world.geometry import ego_to_world
from interfuser_lite.world.scene import CAR, GREEN, PEDESTRIAN, RED, YELLOW, ActorState, EgoTraffic, Scene, StaticMap


def make_scene(actors=(), ego_xy=(0.0, 0.0), ego_yaw=0.0, route_path=None, goals=None,
               traffic: EgoTraffic | None = None, ego_speed=3.0) -> Scene:
    ego = ActorState(0, CAR, ego_xy[0], ego_xy[1], ego_yaw, ego_speed, 4.5, 2.0, 1.5)
    if route_path is None:  # straight ahead along the ego heading
        route_path = ego_to_world(np.stack([np.arange(0, 60.0), np.zeros(60)], 1), np.array(ego_xy), ego_yaw)
    return Scene(
        t_s=0.0, ego=ego, actors=list(actors), lights=[], stop_signs=[],
        static=StaticMap([], [], [], [], [], (-100, -100, 100, 100)), weather="clear_noon",
        ego_traffic=traffic or EgoTraffic(None, math.inf, False, math.inf, False),
        route_path=np.asarray(route_path, dtype=float),
        goal_points=np.zeros((0, 2)) if goals is None else np.asarray(goals, dtype=float))


def actor_at(x_ego, y_ego, kind=CAR, yaw=0.0, length=4.0, width=2.0, speed=2.0, actor_id=1,
             ego_xy=(0.0, 0.0), ego_yaw=0.0):
    """An actor placed at an ego-frame position (yaw relative to the ego)."""
    wx, wy = ego_to_world(np.array([x_ego, y_ego]), np.array(ego_xy), ego_yaw)
    return ActorState(actor_id, kind, float(wx), float(wy), ego_yaw + yaw, speed, length, width, 1.5)


# ----------------------------------------------------------------------------- density map
def test_cell_centres_orientation():
    c = labels.cell_centres()
    assert c.shape == (20, 20, 2)
    assert c[0, 0].tolist() == [17.5, 9.5]      # row 0 far, column 0 left
    assert c[19, 19].tolist() == [-1.5, -9.5]
    assert c[3, 12].tolist() == [17.5 - 3, -(12 - 9.5)]


def test_actor_at_cell_centre_gives_probability_one_and_offsets_add_back():
    # Cell (row 5, column 7): 12.5 m ahead, 2.5 m left; a rotated ego in the world.
    ego_xy, ego_yaw = (30.0, -12.0), 0.7
    a = actor_at(12.5, 2.5, yaw=0.3, length=4.6, width=1.8, speed=4.0, ego_xy=ego_xy, ego_yaw=ego_yaw)
    m = labels.density_map(make_scene([a], ego_xy=ego_xy, ego_yaw=ego_yaw))
    assert m.shape == (20, 20, 7) and m.dtype == np.float32
    assert m[5, 7, 0] == pytest.approx(1.0)
    np.testing.assert_allclose(m[5, 7, 1:3], [0.0, 0.0], atol=1e-5)
    assert m[5, 7, 3] == pytest.approx(0.3, abs=1e-5)
    np.testing.assert_allclose(m[5, 7, 4:], [2.3, 0.9, 4.0], atol=1e-5)
    # Every occupied cell's centre + offset is the actor's centre; probability falls with distance.
    centres = labels.cell_centres()
    occ = m[..., 0] > 0
    assert occ.sum() >= 6
    np.testing.assert_allclose(centres[occ] + m[occ][:, 1:3], np.broadcast_to([12.5, 2.5], (occ.sum(), 2)), atol=1e-5)
    d = np.linalg.norm(centres[occ] - [12.5, 2.5], axis=1)
    np.testing.assert_allclose(m[occ][:, 0], np.sqrt(0.5 / np.maximum(0.5, d)), rtol=1e-5)
    assert (m[~occ] == 0).all()


def test_ahead_left_lands_at_small_row_and_small_column():
    m = labels.density_map(make_scene([actor_at(16.0, 8.0, kind=PEDESTRIAN, length=0.5, width=0.5)]))
    rows, cols = np.nonzero(m[..., 0])
    assert rows.max() <= 3 and cols.max() <= 3
    m = labels.density_map(make_scene([actor_at(0.0, -8.0, kind=PEDESTRIAN, length=0.5, width=0.5)]))
    rows, cols = np.nonzero(m[..., 0])
    assert rows.min() >= 16 and cols.min() >= 16   # beside the ego, right: large row, large column


def test_pedestrian_footprint_enlarged():
    # A 0.9 m square at the centre of cell (7, 9) (10.5 m ahead, 0.5 m left) stays inside it;
    # enlarged x1.5 (1.35 m) it reaches 0.175 m into the four side neighbours (17.5 % > 5 %).
    ped = actor_at(10.5, 0.5, kind=PEDESTRIAN, length=0.9, width=0.9)
    box = actor_at(10.5, 0.5, kind=CAR, length=0.9, width=0.9)   # same size, a vehicle: not enlarged
    m_box = labels.density_map(make_scene([box]))
    m_ped = labels.density_map(make_scene([ped]))
    assert np.argwhere(m_box[..., 0] > 0).tolist() == [[7, 9]]
    assert sorted(np.argwhere(m_ped[..., 0] > 0).tolist()) == [[6, 9], [7, 8], [7, 9], [7, 10], [8, 9]]
    # Half extents stay the true ones.
    occ = m_ped[..., 0] > 0
    np.testing.assert_allclose(m_ped[occ][:, 4:6], 0.45, atol=1e-6)


def test_coverage_threshold():
    # Row 7 spans x in [10, 11]; column 9 spans y in [0, 1].
    car = actor_at(10.5, -0.35, length=0.9, width=1.0)   # y in [-0.85, 0.15]: 15 % of cell (7, 9)
    assert labels.density_map(make_scene([car]))[7, 9, 0] > 0
    car = actor_at(10.5, -0.49, length=0.9, width=1.0)   # y in [-0.99, 0.01]: 1 % of it
    assert labels.density_map(make_scene([car]))[7, 9, 0] == 0


def test_out_of_range_and_behind_absent():
    far = actor_at(30.0, 0.0)
    side = actor_at(5.0, 14.0)
    behind = actor_at(-8.0, 0.0)
    assert labels.density_map(make_scene([far, side, behind])).sum() == 0


def test_nearest_actor_owns_shared_cell_and_parked_included():
    a = actor_at(10.0, 1.0, actor_id=1, length=4.0, width=2.0, speed=1.0)
    b = actor_at(10.0, -1.2, actor_id=2, length=4.0, width=2.0, speed=0.0)
    b.parked = True
    m = labels.density_map(make_scene([a, b]))
    centres = labels.cell_centres()
    occ = m[..., 0] > 0
    owner_xy = centres[occ] + m[occ][:, 1:3]
    for cell_xy, own in zip(centres[occ], owner_xy):
        da, db = np.linalg.norm(cell_xy - [10, 1.0]), np.linalg.norm(cell_xy - [10, -1.2])
        expect = [10, 1.0] if da < db else [10, -1.2]
        np.testing.assert_allclose(own, expect, atol=1e-5)
    assert np.isclose(owner_xy[:, 1], -1.2).any()   # the parked car is in the map


def test_heading_wrapped():
    a = actor_at(10.0, 0.0, yaw=np.pi)       # oncoming
    m = labels.density_map(make_scene([a], ego_yaw=2.0))
    h = m[m[..., 0] > 0][:, 3]
    assert np.all(h >= -np.pi) and np.all(h < np.pi)
    np.testing.assert_allclose(np.abs(h), np.pi, atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(x=st.floats(-1.0, 17.0), y=st.floats(-9.0, 9.0), yaw=st.floats(-3.1, 3.1),
       ego_yaw=st.floats(-3.1, 3.1))
def test_offsets_add_back_property(x, y, yaw, ego_yaw):
    a = actor_at(x, y, yaw=yaw, ego_xy=(5.0, 7.0), ego_yaw=ego_yaw)
    m = labels.density_map(make_scene([a], ego_xy=(5.0, 7.0), ego_yaw=ego_yaw))
    occ = m[..., 0] > 0
    assert occ.any()
    centres = labels.cell_centres()[occ] + m[occ][:, 1:3]
    np.testing.assert_allclose(centres, np.broadcast_to([x, y], (occ.sum(), 2)), atol=1e-4)


def test_normalisation_round_trip_numpy_and_torch():
    m = labels.density_map(make_scene([actor_at(8.0, 1.0, speed=5.0)]))
    n = labels.normalize_density(m)
    assert n.dtype == np.float32
    np.testing.assert_allclose(n[..., 0], m[..., 0])
    np.testing.assert_allclose(n[..., 6], m[..., 6] / 5.0)
    np.testing.assert_allclose(labels.denormalize_density(n), m, atol=1e-6)
    t = torch.from_numpy(m)
    nt = labels.normalize_density(t)
    assert isinstance(nt, torch.Tensor)
    torch.testing.assert_close(nt, torch.from_numpy(n))
    torch.testing.assert_close(labels.denormalize_density(nt), t)


# ----------------------------------------------------------------------------- waypoints
def test_waypoints_straight_route_from_projection():
    # Route along world +y; ego 0.5 m beside it, 3 m past its start, heading north.
    path = np.stack([np.full(40, 10.0), np.arange(40.0)], 1)
    w = labels.waypoints_ego(path, np.array([10.5, 3.0]), np.pi / 2)
    assert w.shape == (10, 2) and w.dtype == np.float32
    np.testing.assert_allclose(w[:, 0], np.arange(2, 21, 2), atol=1e-5)   # measured from the projection
    np.testing.assert_allclose(w[:, 1], 0.5, atol=1e-5)                   # route is 0.5 m to the left


def test_waypoints_curved_route_on_arc():
    # Quarter circle of radius 10 m turning left, densely sampled; ego at its start.
    r = 10.0
    th = np.linspace(0, np.pi, 400)
    path = np.stack([r * np.sin(th), r * (1 - np.cos(th))], 1)
    w = labels.waypoints_ego(path, np.zeros(2), 0.0)
    s = np.arange(2, 21, 2.0)
    expect = np.stack([r * np.sin(s / r), r * (1 - np.cos(s / r))], 1)
    np.testing.assert_allclose(w, expect, atol=0.01)
    assert (w[:, 1] > 0).all()   # a left turn is positive y


def test_waypoints_extrapolate_past_route_end_and_degenerate():
    path = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 0.0]])     # duplicate point, short route
    w = labels.waypoints_ego(path, np.zeros(2), 0.0)
    np.testing.assert_allclose(w[:, 0], np.arange(2, 21, 2), atol=1e-5)
    w = labels.waypoints_ego(np.zeros((0, 2)), np.array([3.0, 3.0]), 1.0)
    np.testing.assert_allclose(w[:, 0], np.arange(2, 21, 2), atol=1e-5)


def test_projection_ignores_far_part_of_looping_route():
    # Route goes east 80 m, turns back west 3 m north of the start; ego at x=70 sits near the
    # first leg only.
    out = np.stack([np.arange(0, 81.0), np.zeros(81)], 1)
    back = np.stack([np.arange(80, -1, -1.0), np.full(81, 3.0)], 1)
    path = np.concatenate([out, back])
    w = labels.waypoints_ego(path, np.array([2.0, 1.6]), 0.0)
    # nearest is the return leg (1.4 m) but it is beyond the 60 m window: stays on the out leg.
    np.testing.assert_allclose(w[0], [2.0, -1.6], atol=1e-5)


# ----------------------------------------------------------------------------- goal, traffic
def test_goal_and_speed_and_make_labels():
    sc = make_scene(goals=[[0.0, 30.0], [50.0, 50.0]], ego_yaw=np.pi / 2, ego_speed=4.25)
    lab = labels.make_labels(sc)
    np.testing.assert_allclose(lab["goal"], [30.0, 0.0], atol=1e-5)
    assert lab["speed"] == np.float32(4.25)
    assert set(lab) == {"waypoints", "goal", "goal_next", "speed", "density_map", "traffic"}
    np.testing.assert_allclose(lab["goal_next"], [50.0, -50.0], atol=1e-5)   # the goal after the target
    assert lab["density_map"].shape == (20, 20, 7)
    orc = labels.oracle_perception(sc)
    np.testing.assert_array_equal(orc["density_map"], lab["density_map"])
    np.testing.assert_array_equal(orc["traffic"], lab["traffic"])


def test_select_goal_skips_goals_nearer_than_the_lookahead():
    goals = np.array([[8.0, 0.0], [8.0, 15.0], [40.0, 15.0]])    # junction entry, its exit, further on
    ego = np.array([0.0, 0.0])
    np.testing.assert_array_equal(labels.select_goal(goals, ego), goals[0])          # 0 m: the paper's next goal
    np.testing.assert_array_equal(labels.select_goal(goals, ego, 8.0), goals[0])     # exactly 8 m counts
    np.testing.assert_array_equal(labels.select_goal(goals, ego, 10.0), goals[1])    # the exit shows the turn
    np.testing.assert_array_equal(labels.select_goal(goals, ego, 100.0), goals[2])   # none that far: the last
    assert labels.select_goal(np.zeros((0, 2)), ego, 20.0) is None
    sc = make_scene(goals=goals.tolist(), ego_yaw=0.0)
    np.testing.assert_allclose(labels.make_labels(sc, goal_lookahead_m=10.0)["goal"], [8.0, 15.0], atol=1e-5)
    np.testing.assert_allclose(labels.goal_ego(sc), [8.0, 0.0], atol=1e-5)


def test_select_goals_gives_the_target_and_the_goals_after_it():
    goals = np.array([[8.0, 0.0], [8.0, 15.0], [40.0, 15.0]])    # junction entry, its exit, further on
    ego = np.array([0.0, 0.0])
    np.testing.assert_array_equal(labels.select_goals(goals, ego, 0.0, 2), goals[:2])    # the exit shows the turn
    np.testing.assert_array_equal(labels.select_goals(goals, ego, 10.0, 2), goals[1:])
    np.testing.assert_array_equal(labels.select_goals(goals, ego, 100.0, 2), goals[[2, 2]])  # the last, repeated
    np.testing.assert_array_equal(labels.select_goals(goals[:1], ego, 0.0, 3), goals[[0, 0, 0]])
    assert labels.select_goals(np.zeros((0, 2)), ego, 0.0, 2) is None
    sc = make_scene(goals=goals.tolist(), ego_yaw=0.0)
    lab = labels.make_labels(sc)
    np.testing.assert_allclose(lab["goal"], [8.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(lab["goal_next"], [8.0, 15.0], atol=1e-5)
    np.testing.assert_allclose(labels.make_labels(sc, goal_lookahead_m=10.0)["goal_next"], [40.0, 15.0], atol=1e-5)
    done = make_scene(goals=np.zeros((0, 2)).tolist(), ego_yaw=0.0)      # every goal reached: the route's end
    np.testing.assert_array_equal(labels.goals_ego(done, 0.0, 2)[0], labels.goals_ego(done, 0.0, 2)[1])


@pytest.mark.parametrize("traffic, expect", [
    (EgoTraffic(RED, 12.0, False, math.inf, False), [1, 0, 0]),
    (EgoTraffic(YELLOW, 14.0, False, math.inf, False), [1, 0, 0]),
    (EgoTraffic(YELLOW, 16.0, False, math.inf, False), [0, 0, 0]),
    (EgoTraffic(RED, 35.0, False, math.inf, False), [0, 0, 0]),        # too far yet
    (EgoTraffic(GREEN, 5.0, False, math.inf, False), [0, 0, 0]),
    (EgoTraffic(None, math.inf, True, 6.0, False), [0, 1, 0]),
    (EgoTraffic(None, math.inf, True, 25.0, False), [0, 0, 0]),
    (EgoTraffic(None, math.inf, False, 4.0, True), [0, 0, 1]),         # served sign, in junction
    (EgoTraffic(RED, 3.0, True, 3.0, True), [1, 1, 1]),
])
def test_traffic_labels(traffic, expect):
    t = labels.traffic_labels(make_scene(traffic=traffic))
    assert t.dtype == np.float32
    assert t.tolist() == expect
