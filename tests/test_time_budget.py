"""time_budget.py: where a drive's time goes, against the world's truth."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from interfuser_lite.driving import time_budget as TB
from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.driving.decode import KIND_PEDESTRIAN, KIND_VEHICLE, Detections
from interfuser_lite.driving.safety_controller import StepRecord
from interfuser_lite.driving.tracker import HORIZONS_S, Forecast
from interfuser_lite.evaluate import run_one
from interfuser_lite.world.scene import GREEN, PEDESTRIAN, RED, ActorState, EgoTraffic
from interfuser_lite.world.vehicle import DT_S

STRAIGHT = np.stack([np.arange(1, 11) * 2.0, np.zeros(10)], axis=-1)   # (10, 2) waypoints, 2 m apart, ego frame


def forecast(boxes: list[list[float]], kinds: list[int]) -> Forecast:
    """Static objects: the same (N, 5) boxes at every horizon."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    return Forecast(horizons_s=HORIZONS_S, now=b, boxes=[b for _ in HORIZONS_S], track_ids=np.arange(len(b)),
                    velocities=np.zeros((len(b), 2)), kinds=np.asarray(kinds, dtype=np.int64))


def record(fc: Forecast | None = None, v_plan: float = 6.5, stop_reason: str | None = None,
           plan_reason: str | None = None, forced: bool = False) -> StepRecord:
    return StepRecord(0.0, Detections.empty(), fc, STRAIGHT, (20.0, 20.0), (18.0, 18.0), None, 6.5, v_plan,
                      plan_reason, 3.0, v_desired=v_plan, stop_reason=stop_reason, forced_forward=forced)


def scene(actors_ego: list[tuple[float, float]] = (), light: str | None = None, sign: bool = False):
    """The ego at the origin facing +x (so world = ego frame), pedestrians at the given points."""
    ego = ActorState(0, "car", 0.0, 0.0, 0.0, 3.0, 4.5, 1.9, 1.5)
    actors = [ActorState(i + 1, PEDESTRIAN, x, y, 0.0, 0.0, 0.5, 0.5, 1.8) for i, (x, y) in enumerate(actors_ego)]
    traffic = EgoTraffic(light, 8.0 if light else np.inf, sign, 6.0 if sign else np.inf, False)
    return SimpleNamespace(t_s=0.0, ego=ego, actors=actors, ego_traffic=traffic)


def test_the_blocking_object_is_the_first_one_the_ego_would_reach():
    fc = forecast([[12.0, 0.0, 0.0, 4.5, 1.9], [6.0, 0.3, 0.0, 1.0, 1.0], [8.0, 9.0, 0.0, 4.5, 1.9]],
                  [KIND_VEHICLE, KIND_PEDESTRIAN, KIND_VEHICLE])
    assert TB.blocking_object(record(fc)) == 1
    assert TB.blocking_object(record(forecast([[8.0, 9.0, 0.0, 4.5, 1.9]], [KIND_VEHICLE]))) is None   # off the path
    assert TB.blocking_object(record(forecast([], []))) is None
    assert TB.blocking_object(record(None)) is None


def test_a_blocker_is_real_misplaced_or_a_phantom_against_the_true_actors():
    fc = forecast([[6.0, 0.0, 0.0, 1.0, 1.0]], [KIND_PEDESTRIAN])
    held = record(fc, v_plan=1.0)
    # A true pedestrian 0.5 m off the path's centre line: its own box blocks the path too.
    assert TB.classify_step(held, scene([(6.5, 0.5)]), 0) == ("object: real", "pedestrian")
    # 1.35 m from the detection, but beside the path (the ego's half width 0.95 + its 0.25 < 1.6): misplaced.
    assert TB.classify_step(held, scene([(6.0, 1.6)]), 0) == ("object: misplaced", "pedestrian")
    assert TB.classify_step(held, scene([(6.0, 3.0)]), 0) == ("object: phantom", "pedestrian")   # 2.75 m from its box
    assert TB.classify_step(held, scene(), 0) == ("object: phantom", "pedestrian")


def test_a_true_actor_walking_into_the_path_within_a_second_is_real():
    walker = ActorState(1, PEDESTRIAN, 6.0, 2.5, -np.pi / 2, 1.5, 0.5, 0.5, 1.8)   # 1.5 m/s towards the path
    sc = scene()
    sc.actors = [walker]
    held = record(forecast([[6.0, 1.2, 0.0, 1.0, 1.0]], [KIND_PEDESTRIAN]), v_plan=1.0)
    assert TB.classify_step(held, sc, 0) == ("object: real", "pedestrian")
    walker.speed_mps = 0.0                                                         # standing: beside the path
    assert TB.classify_step(held, sc, 0) == ("object: misplaced", "pedestrian")
    # Not held back (the plan is near v_route): driving, whatever is in the path.
    assert TB.classify_step(record(held.forecast, v_plan=6.0), scene(), 0) == ("driving", None)


def test_rules_are_checked_against_the_true_light_and_sign():
    assert TB.classify_step(record(stop_reason="light"), scene(light=RED), None)[0] == "light: red"
    assert TB.classify_step(record(stop_reason="light"), scene(light=GREEN), None)[0] == "light: misread"
    assert TB.classify_step(record(stop_reason="light"), scene(), None)[0] == "light: misread"
    assert TB.classify_step(record(stop_reason="stop_sign"), scene(sign=True), None)[0] == "stop sign"
    assert TB.classify_step(record(stop_reason="stop_sign"), scene(), None)[0] == "stop sign: misread"
    assert TB.classify_step(record(stop_reason="stop_sign"), scene(), None, sign_served_recently=True)[0] == "stop sign"
    assert TB.classify_step(record(stop_reason="light", forced=True), scene(light=RED), None)[0] == "pushed"
    assert TB.classify_step(record(v_plan=0.0, plan_reason="lp_infeasible"), scene(), None)[0] == "held: no object"
    assert TB.classify_step(record(v_plan=0.5), scene(), None)[0] == "driving"   # accelerating, nothing ahead


def test_the_oracle_misreads_nothing_and_sees_no_phantom_and_the_seconds_add_up():
    steps = 400
    r = run_one("oracle", DrivingConfig(), "town05", "short-00", 0, "dusk", max_steps=steps, time_budget=True)
    budget = r["time_budget"]
    assert sum(budget["seconds"].values()) == pytest.approx(steps * DT_S, abs=1e-6)
    assert budget["seconds"]["light: misread"] == budget["seconds"]["stop sign: misread"] == 0.0
    assert budget["seconds"]["object: phantom"] == budget["seconds"]["object: misplaced"] == 0.0
    assert budget["seconds"]["object: real"] > 0.0          # short-00 starts with a pedestrian stepping out
    assert budget["objects"] and all(k.startswith("real ") for k in budget["objects"])
    # Without the switch the metrics are the same, and carry no budget.
    plain = run_one("oracle", DrivingConfig(), "town05", "short-00", 0, "dusk", max_steps=steps)
    assert "time_budget" not in plain and plain == {k: v for k, v in r.items() if k != "time_budget"}


def test_an_agent_without_the_safety_controller_is_refused():
    with pytest.raises(ValueError, match="ExpertAgent has no safety controller"):
        run_one("expert", DrivingConfig(), "town05", "short-00", 0, "dusk", max_steps=2, time_budget=True)
    with pytest.raises(ValueError, match="time_budget=True"):
        TB.report([{"route": "short-00", "seed": 0, "DS": 1.0}], "expert", "town05", "dusk")


def test_evaluate_cli_writes_the_budget_table_json_and_figure(tmp_path, capsys):
    from interfuser_lite.__main__ import main

    out = tmp_path / "budget"
    assert main(["evaluate", "--agent", "oracle", "--routes", "short-00", "--seeds", "0", "--max-steps", "60",
                 "--time-budget", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    line = [x for x in printed if x.startswith("time budget:")][0]
    causes = [x for x in printed if x.startswith("collisions by cause:")][0]
    assert json.loads(causes.split(":", 1)[1]) == dict.fromkeys(TB.COLLISION_CAUSES, 0)   # 3 s, no collision
    assert sum(json.loads(line.split(":", 1)[1]).values()) == pytest.approx(1.0, abs=1e-2)
    report = json.loads((out / "time_budget.json").read_text())
    assert report["runs"][0]["route"] == "short-00" and list(report["total_s"]) == list(TB.CATEGORIES)
    assert sum(report["total_s"].values()) == pytest.approx(60 * DT_S, abs=1e-6)
    assert "| short-00 | 0 |" in (out / "time_budget.md").read_text()
    assert (out / "time_budget.png").read_bytes()[:4] == b"\x89PNG"
    assert "time_budget" in json.loads((out / "results.json").read_text())["results"][0]


def test_the_red_after_a_missed_green_is_the_misreads_fault():
    meter = TB.TimeMeter(SimpleNamespace(controller=SimpleNamespace(last_record=None, ego_length=4.5,
                                                                    ego_width=1.9)))
    steps = [("light", RED), ("light", GREEN), ("light", RED), (None, None), ("light", RED)]
    for t, (reason, light) in enumerate(steps):
        meter.controller.last_record = record(stop_reason=reason)
        meter.controller.last_record.t_s = float(t)
        world = SimpleNamespace(scene=lambda light=light: scene(light=light), tracker=SimpleNamespace(events=[]))
        meter.on_step(world, None, None)
    # red (waited for), green misread, the red after it (caused by the miss), driving, a new red
    assert meter.seconds["light: red"] == pytest.approx(2 * DT_S)
    assert meter.seconds["light: misread"] == pytest.approx(2 * DT_S)
    assert meter.seconds["driving"] == pytest.approx(DT_S)


def test_the_map_area_is_what_the_density_map_covers():
    #          ahead, in the map | 19 m right | behind the ego | 11 m left, its corner inside
    boxes = np.array([[8.0, 0.0, 0.0, 4.5, 1.9], [8.0, -19.0, 0.0, 4.5, 1.9], [-6.0, 0.0, 0.0, 4.5, 1.9],
                      [8.0, 11.0, 0.0, 4.5, 1.9]])
    assert TB.in_map(boxes).tolist() == [True, False, False, True]
    assert TB.box_distances(np.array([[8.0, 2.0]]), boxes[:1])[0, 0] == pytest.approx(2.0 - 0.95)


def test_a_collision_is_blamed_on_what_the_car_could_have_known_a_second_before():
    assert TB.REACT_S == 1.0
    assert TB.collision_cause("building 4", 5.0, None, None) == "building"
    assert TB.collision_cause("car 3", 0.2, 3.0, 3.0) == "ego standing"        # it drove into the ego
    assert TB.collision_cause("car 3", 5.0, 3.0, 2.0) == "seen"                # tracked for 2 s: the plan failed
    assert TB.collision_cause("car 3", 5.0, 3.0, 0.5) == "missed"              # in view 3 s, tracked late
    assert TB.collision_cause("car 3", 5.0, 3.0, None) == "missed"
    assert TB.collision_cause("car 3", 5.0, 0.6, 0.4) == "outside the map"     # came in too late for any detector
    assert TB.collision_cause("pedestrian 7", 5.0, None, None) == "outside the map"


def test_the_oracles_collision_is_attributed_once_with_its_history():
    # The oracle (lp) on short-03, seed 2 (results/controllers/lp) is hit at 51.45 s by the
    # scripted car 200002 while it stands.
    r = run_one("oracle", DrivingConfig(), "town05", "short-03", 2, "clear_noon", max_steps=1040,
                time_budget=True)
    events = [e for e in r["events"] if e["kind"].startswith("collision")]
    hits = r["time_budget"]["collisions"]
    assert [(h["t_s"], h["detail"]) for h in hits] == [(e["t_s"], e["detail"]) for e in events] != []
    hit = hits[0]
    assert hit["cause"] == "ego standing" and hit["ego_speed_mps"] < TB.STANDING_MPS
    # Ground-truth perception tracks an actor soon after it comes into the map's area, never before.
    assert hit["in_map_s"] is not None and hit["seen_s"] is not None
    assert 0.0 <= hit["in_map_s"] - hit["seen_s"] <= 0.5
    rep = TB.report([r], "oracle", "town05", "clear_noon")
    assert rep["collision_causes"]["ego standing"] == 1 and sum(rep["collision_causes"].values()) == 1
    assert "Collisions by cause: ego standing 1." in TB.markdown(rep)
