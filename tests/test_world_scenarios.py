"""The four adversarial events: each triggers at its route point, the naive agent meets it,
the expert handles it (world/scenarios.py)."""
from __future__ import annotations

import pytest

from interfuser_lite.world.expert import ExpertAgent, NaiveAgent
from interfuser_lite.world.routes import (
    CROSSING_TRAFFIC,
    LEAD_BRAKING,
    PEDESTRIAN_FROM_PARKED,
    RED_LIGHT_RUNNER,
    make_route,
)
from interfuser_lite.world.runner import observe
from interfuser_lite.world.simulation import World

# (town, route, kind): the route's first event is of that kind, within its first ~60 m
CASES = [("town05", "short-00", PEDESTRIAN_FROM_PARKED, "collision_pedestrian"),
         ("town05", "short-03", LEAD_BRAKING, "collision_vehicle"),
         ("town02", "short-05", RED_LIGHT_RUNNER, "collision_vehicle"),
         ("town02", "short-09", CROSSING_TRAFFIC, "collision_vehicle")]


def run_past_first_event(town, route, agent):
    w = World(town, route, seed=0, n_vehicles=0, n_pedestrians=0)
    event = w.events[0]
    agent.reset(w.route)
    while not w.done and w.ego_s < event.spec.s_m + 15.0 and w.t_s < 90.0:
        w.step(agent.run_step(observe(w, agent)))
    return w, event


@pytest.mark.parametrize("town, route, kind, collision", CASES)
def test_event_challenges_the_naive_agent(town, route, kind, collision):
    assert make_route(town, route, 0).events[0].kind == kind
    w, event = run_past_first_event(town, route, NaiveAgent())
    assert event.state != "pending" and event.t_trigger is not None
    hits = [e for e in w.metrics()["events"] if e["kind"] == collision]
    assert hits and int(hits[0]["detail"].split()[-1]) >= 200_000     # it hit the event's own actor


@pytest.mark.parametrize("town, route, kind, collision", CASES)
def test_expert_handles_the_event(town, route, kind, collision):
    w, event = run_past_first_event(town, route, ExpertAgent())
    assert event.state != "pending"
    assert w.metrics()["events"] == [] and w.ego_s >= event.spec.s_m + 15.0


def test_noisy_expert_drifts_off_the_lane_centre_and_recovers():
    """Recovery data (world/expert.py NoisyExpert): perturbed for a share of the drive, laterally
    further from the route than the clean expert, and still completing its route; seeded."""
    import numpy as np

    from interfuser_lite.world.expert import NoisyExpert
    from interfuser_lite.world.runner import run_route

    def drive(agent):
        flags = []
        res = run_route("town02", "short-00", agent, seed=3,
                        on_step=lambda w, o, c: flags.append(getattr(agent, "perturbed", False)))
        path = make_route("town02", "short-00", 3).path
        lateral = np.array([np.linalg.norm(path - p, axis=1).min() for p in res.trajectory[::5, 1:3]])
        return res, np.mean(flags), lateral

    clean, _, lat_clean = drive(ExpertAgent())
    noisy, share, lat_noisy = drive(NoisyExpert(0.5, seed=7))
    again, _, lat_again = drive(NoisyExpert(0.5, seed=7))
    assert noisy.metrics["RC"] == 100.0 and noisy.metrics["end_reason"] == "route_completed"
    assert 0.1 < share < 0.6
    assert np.percentile(lat_noisy, 95) > np.percentile(lat_clean, 95)
    assert np.array_equal(lat_noisy, lat_again)
    with pytest.raises(ValueError, match="rate_hz"):
        NoisyExpert(-1.0, seed=0)


def test_lapse_noise_holds_the_wheel_and_drifts_further():
    """"lapse" perturbations (world/expert.py): the steering is the onset's command plus the
    offset, held while the lapse lasts; the car drifts beyond the ~1 m that "offset" noise
    reaches, and the expert still brings it back to complete the route."""
    import numpy as np

    from interfuser_lite.world.expert import NoisyExpert
    from interfuser_lite.world.runner import run_route

    def drive(agent):
        steers, flags = [], []

        def on_step(w, o, c):
            steers.append(c.steer)
            flags.append(agent.perturbed)

        res = run_route("town02", "short-00", agent, seed=3, on_step=on_step)
        path = make_route("town02", "short-00", 3).path
        lateral = np.array([np.linalg.norm(path - p, axis=1).min() for p in res.trajectory[:, 1:3]])
        return res, np.array(steers), np.array(flags), lateral

    res_o, _, _, lat_o = drive(NoisyExpert(0.5, seed=7, mode="offset"))
    res_l, steer, flags, lat_l = drive(NoisyExpert(0.5, seed=7, mode="lapse"))
    assert res_l.metrics["end_reason"] == "route_completed"
    # held: within each perturbation the command does not change (the expert does not correct)
    onsets = np.flatnonzero(np.diff(flags.astype(int)) == 1) + 1
    assert len(onsets) >= 3
    for k in onsets:
        end = k + int(np.argmin(flags[k:])) if not flags[k:].all() else len(flags)
        assert np.ptp(steer[k:end]) < 1e-9
    assert lat_o.max() < 1.2 and lat_l.max() > 1.5
    with pytest.raises(ValueError, match="mode"):
        NoisyExpert(0.5, seed=0, mode="swerve")
