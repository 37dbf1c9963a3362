"""Each infraction type triggered by a scripted agent (world/infractions.py via World)."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.world.expert import ExpertAgent, NaiveAgent, pure_pursuit_steer
from interfuser_lite.world.infractions import (
    AGENT_BLOCKED,
    COLLISION_PEDESTRIAN,
    COLLISION_STATIC,
    COLLISION_VEHICLE,
    RED_LIGHT,
    ROUTE_COMPLETED,
    ROUTE_DEVIATION,
    ROUTE_TIMEOUT,
    STOP_SIGN,
)
from interfuser_lite.world.pedestrians import Crosser
from interfuser_lite.world.runner import observe
from interfuser_lite.world.scene import CAR, ActorState
from interfuser_lite.world.simulation import World
from interfuser_lite.world.towns import LIGHTS, STOP
from interfuser_lite.world.vehicle import Control

LIGHT_ROUTE = ("town01", "short-10")   # first junction: traffic lights, straight on
STOP_ROUTE = ("town01", "short-09")    # first junction: all-way stop


def empty_world(town_route, **kw):
    return World(*town_route, seed=0, events=False, n_vehicles=0, n_pedestrians=0, **kw)


def drive(world, agent, until_s=None, max_steps=4000):
    agent.reset(world.route)
    while not world.done and world.steps < max_steps:
        if until_s is not None and world.ego_s >= until_s:
            break
        world.step(agent.run_step(observe(world, agent)))
    return world.metrics()


def kinds(metrics):
    return [e["kind"] for e in metrics["events"]]


def test_empty_route_completes_clean():
    m = drive(empty_world(("town01", "short-00")), NaiveAgent())
    assert m["end_reason"] == ROUTE_COMPLETED and m["RC"] == 100.0 and m["IS"] == 1.0 and m["DS"] == 100.0


def test_one_red_light_gives_one_event_and_is_070():
    w = empty_world(LIGHT_ROUTE)
    jc = w.route.junctions[0]
    assert jc.control == LIGHTS
    other = (jc.approach + 1) % len(w.town.junctions[jc.junction_id].approaches)
    w.lights.force_green(jc.junction_id, other, 0.0, 1e9)     # the ego's approach is red throughout
    m = drive(w, NaiveAgent(), until_s=jc.s_out + 5.0)
    assert kinds(m) == [RED_LIGHT]
    assert m["IS"] == pytest.approx(0.70)
    assert m["events"][0]["t_s"] > 0 and np.isfinite(m["events"][0]["x"])


def test_green_light_gives_no_event_and_expert_waits_at_red():
    w = empty_world(LIGHT_ROUTE)
    jc = w.route.junctions[0]
    w.lights.force_green(jc.junction_id, jc.approach, 0.0, 1e9)
    assert kinds(drive(w, NaiveAgent(), until_s=jc.s_out + 5.0)) == []
    w = empty_world(LIGHT_ROUTE)
    other = (jc.approach + 1) % len(w.town.junctions[jc.junction_id].approaches)
    w.lights.force_green(jc.junction_id, other, 0.0, 60.0)
    m = drive(w, ExpertAgent(), until_s=jc.s_out + 5.0)
    assert RED_LIGHT not in kinds(m) and w.t_s > 60.0      # it waited for the green


def test_stop_sign_run_vs_served():
    w = empty_world(STOP_ROUTE)
    jc = w.route.junctions[0]
    assert jc.control == STOP
    m = drive(w, NaiveAgent(), until_s=jc.s_out + 5.0)
    assert kinds(m) == [STOP_SIGN] and m["IS"] == pytest.approx(0.80)
    w = empty_world(STOP_ROUTE)
    seen_stop = []
    agent = ExpertAgent()
    agent.reset(w.route)
    while w.ego_s < jc.s_out + 5.0:
        w.step(agent.run_step(observe(w, agent)))
        seen_stop.append(w.ego.speed_mps)
    assert kinds(w.metrics()) == [] and min(seen_stop[100:]) < 0.1


def obstacle_ahead(world, s_ahead):
    i = int(np.searchsorted(world.route.path_s, s_ahead))
    p, q = world.route.path[i], world.route.path[i + 1]
    return p, float(np.arctan2(*(q - p)[::-1]))


def test_static_collision_with_parked_car_counts_once():
    w = empty_world(("town01", "short-00"))
    p, h = obstacle_ahead(w, 30.0)
    w.parked.append(ActorState(999_999, CAR, float(p[0]), float(p[1]), h, 0.0, 4.5, 1.9, 1.5, parked=True))
    w._parked_arrays()
    m = drive(w, NaiveAgent(), until_s=45.0)
    assert kinds(m) == [COLLISION_STATIC] and m["IS"] == pytest.approx(0.65)


def test_vehicle_collision():
    w = empty_world(("town01", "short-00"))
    i = int(np.searchsorted(w.route.path_s, 30.0))
    k = w.fleet.add(999, "car", int(w.route.path_lane[i]), float(w.route.path_lane_s[i]), v=0.0, v0=0.1)
    w.fleet.forced_decel[k] = 9.0
    m = drive(w, NaiveAgent(), until_s=45.0)
    assert kinds(m) == [COLLISION_VEHICLE] and m["IS"] == pytest.approx(0.60)


def test_pedestrian_collision():
    w = empty_world(("town01", "short-00"))
    p, h = obstacle_ahead(w, 30.0)
    normal = np.array([-np.sin(h), np.cos(h)])
    w.peds.crossers.append(Crosser(5000, p - normal * 3, p + normal * 3, 1.0, [], u=3.0, scripted=True))
    m = drive(w, NaiveAgent(), until_s=45.0)
    assert kinds(m) == [COLLISION_PEDESTRIAN] and m["IS"] == pytest.approx(0.50)
    assert m["events"][0]["kind"] == COLLISION_PEDESTRIAN


class OffsetAgent:
    """Follows the route shifted `offset_m` to the left between route distances [s0, s1]."""
    observation_kind = "privileged"

    def __init__(self, offset_m, s0, s1, world):
        self.offset_m, self.s0, self.s1, self.world = offset_m, s0, s1, world

    def reset(self, route):
        p = route.path
        d = np.gradient(p, axis=0)
        n = np.stack([-d[:, 1], d[:, 0]], 1) / np.linalg.norm(d, axis=1, keepdims=True)
        shift = np.where((route.path_s >= self.s0) & (route.path_s <= self.s1), self.offset_m, 0.0)
        self.path = p + n * shift[:, None]

    def run_step(self, obs):
        e = obs.scene.ego
        i = self.world.ego_idx
        steer = pure_pursuit_steer(self.path[i:], e.xy, e.yaw_rad, e.speed_mps)
        return Control(steer, 0.4 if e.speed_mps < 5 else 0.0, 0.0)


def test_outside_route_lanes_penalty_is_proportional():
    w = empty_world(("town01", "short-00"))
    agent = OffsetAgent(3.5, 20.0, 60.0, w)      # one lane to the left (the opposite lane) for ~40 m
    m = drive(w, agent)
    assert m["end_reason"] == ROUTE_COMPLETED
    assert 8.0 < m["outside_pct"] < 30.0
    assert m["IS"] == pytest.approx(1.0 - m["outside_pct"] / 100.0)
    assert kinds(m) == []


def test_route_deviation_ends_the_route():
    w = empty_world(("town01", "short-00"))

    class Circler:
        observation_kind = "privileged"
        def reset(self, route): pass
        def run_step(self, obs): return Control(0.1, 0.3, 0.0)   # a wide left arc off the route

    m = drive(w, Circler())
    assert m["end_reason"] == ROUTE_DEVIATION and kinds(m)[-1] == ROUTE_DEVIATION
    assert m["RC"] < 20.0


def test_agent_blocked_ends_the_route():
    w = empty_world(("town01", "short-00"))

    class Parker:
        observation_kind = "privileged"
        def reset(self, route): pass
        def run_step(self, obs): return Control(0.0, 0.0, 1.0)

    m = drive(w, Parker(), max_steps=3000)
    assert m["end_reason"] == AGENT_BLOCKED and kinds(m) == [AGENT_BLOCKED]
    assert m["duration_s"] == pytest.approx(90.0, abs=0.1) and m["RC"] == 0.0 and m["IS"] == 1.0


def test_route_timeout():
    w = empty_world(("town01", "short-00"))
    w.tracker.timeout_s = 5.0
    m = drive(w, NaiveAgent())
    assert m["end_reason"] == ROUTE_TIMEOUT and 0.0 < m["RC"] < 100.0


def test_stepping_after_the_end_is_an_error():
    w = empty_world(("town01", "short-00"))
    w.tracker.timeout_s = 0.1
    drive(w, NaiveAgent())
    with pytest.raises(RuntimeError, match="ended"):
        w.step(Control())
