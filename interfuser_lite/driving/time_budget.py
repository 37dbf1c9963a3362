"""Where a drive's time goes: each control step of a closed-loop drive put in one category.

A learned driver that runs out of time (the route's timeout) is held back by something, and
the DS table cannot say by what. This module drives an agent with the safety controller
(`agent.InterFuserAgent`: the model, a diagnosis mix, or the oracle) and, at every 20 Hz
control step, compares what held the car with the ground truth of the world at that step:

    pushed             the deadlock timeout pushes the car forward (safety_controller.DeadlockTimeouts)
    light: red         the light rule brakes, and the light ahead is red or yellow
    light: misread     the light rule brakes, and the light ahead is green (or there is none); and
                       the red that follows until the car drives again (the wait for the next
                       green, caused by the green it missed; `TimeMeter` only)
    stop sign          the stop-sign rule holds the car, and an unserved sign is ahead (or one
                       was served in the last SIGN_MEMORY_S: the rule stands STOP_HOLD_S at the
                       line after the world has counted the stop)
    stop sign: misread the stop-sign rule holds the car with no sign ahead
    object: real       an object limits the free path (`blocking_object`), the speed rule plans
                       less than HELD_FRACTION x v_route (or no feasible speed), the object lies
                       within REAL_WITHIN_M of a true actor's box, and that actor's true box (now,
                       or moved at its true velocity for 0.5 s or 1 s) blocks the path too
    object: misplaced  ... a true actor is that near, but its true box leaves the path free: the
                       detector put a real actor (a car parked at the kerb, a pedestrian on the
                       pavement) where it is not
    object: phantom    ... no true actor is that near: the detector saw something that is not there
    held: no object    the LP is infeasible with no forecast box in the path
    driving            nothing holds the car back (accelerating from a stop included)

Held-back object time is also split by the kind the detector gave the object (vehicle,
bicycle, pedestrian). The seconds of every category sum to the drive's simulated time.
Truth is read from `World.scene()` (every actor, the light and the stop sign of the ego's
approach), never from what the agent saw. docs/DESIGN.md section 7 (closed-loop evaluation).

Each collision is also given a cause, from what the car could see in the seconds before it:

    building           the ego hit a building: it left the road (the waypoints or the steering)
    ego standing       the ego stood (below STANDING_MPS): the other party drove into it
    outside the map    the actor came into the density map's area (20 m x 20 m, labels.py) less than
                       REACT_S before the collision: no perception of this map could warn earlier
    missed             it was in the map's area REACT_S before, but not yet in the controller's
                       tracks: the detector (or the tracker's confirmation) found it too late
    seen               it was in the tracks REACT_S before: the forecast, the speed rule or the
                       waypoints did not keep clear of an object the controller knew of

REACT_S is the safety controller's longest horizon (1 s, safe_distance.SAFE_HORIZONS_S): an object
first known later than that falls inside its own horizon.

`TimeMeter(agent).on_step` measures any drive (lesson 10 passes it to its own);
`evaluate.evaluate_routes(..., time_budget=True)` carries one on every route, and `report` sums them.

CLI: python -m interfuser_lite evaluate --agent interfuser --routes short --seeds 0 --weather dusk \
        --time-budget --out DIR   -> also DIR/time_budget.json, DIR/time_budget.md, DIR/time_budget.png
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.driving.decode import KIND_NAMES
from interfuser_lite.driving.safe_distance import SAFE_HORIZONS_S, free_distances
from interfuser_lite.driving.safety_controller import StepRecord
from interfuser_lite.labels import CELL_M, GRID_AHEAD_M, GRID_HALF_WIDTH_M, GRID_SIZE
from interfuser_lite.world.geometry import world_to_ego
from interfuser_lite.world.scene import RED, YELLOW, Scene
from interfuser_lite.world.vehicle import DT_S, EGO_LENGTH_M, EGO_WIDTH_M

CATEGORIES = ("driving", "light: red", "light: misread", "stop sign", "stop sign: misread",
              "object: real", "object: misplaced", "object: phantom", "held: no object", "pushed")
HELD_FRACTION = 0.5      # the speed rule "holds" the car when v_plan < this x v_route
REAL_WITHIN_M = 1.5      # [m] a blocking detection this near a true actor's box is that actor
RUN_SCORES = ("DS", "RC", "IS", "end_reason", "duration_s")   # a run's metrics the budget report keeps
SIGN_MEMORY_S = 3.0      # [s] a stop sign served this recently still explains the stop-sign rule
COLLISION_CAUSES = ("building", "ego standing", "outside the map", "missed", "seen")
REACT_S = SAFE_HORIZONS_S[-1]   # [s] known this long before a collision, an actor could be avoided
STANDING_MPS = 0.5       # [m/s] the ego slower than this at a collision stood
LOOKBACK_S = 5.0         # [s] how far back each actor's history is kept
WATCH_RADIUS_M = 30.0    # [m] actors this near the ego (either axis) have a history


def blocking_object(record: StepRecord, ego_length: float = EGO_LENGTH_M, ego_width: float = EGO_WIDTH_M) -> int | None:
    """Index (into record.forecast) of the tracked object whose 0.5 s or 1 s forecast box
    stops the ego's sweep along the waypoints first; None when no box blocks the path."""
    fc = record.forecast
    if fc is None or len(fc.track_ids) == 0:
        return None
    n = len(fc.track_ids)
    free, path_end = _sweep(record, [fc.at(h)[k:k + 1] for h in SAFE_HORIZONS_S for k in range(n)],
                            ego_length, ego_width)
    per_object = np.asarray(free).reshape(len(SAFE_HORIZONS_S), n).min(axis=0)
    k = int(np.argmin(per_object))
    return k if per_object[k] < path_end else None


def _sweep(record: StepRecord, box_sets: list[np.ndarray], ego_length: float,
           ego_width: float) -> tuple[list[float], float]:
    """(free distance [m] of each box set, the path's whole length [m]) in one sweep along the
    record's waypoints: an empty set leaves the whole path free."""
    free = free_distances(record.waypoints, [*box_sets, np.zeros((0, 5))], ego_length, ego_width)
    return free[:-1], free[-1]


def true_boxes(scene: Scene, horizon_s: float = 0.0) -> np.ndarray:
    """(N, 5) [x, y, yaw, length, width] of every true actor (parked ones included), ego frame,
    moved at its true speed along its heading for horizon_s [s] (constant velocity)."""
    if not scene.actors:
        return np.zeros((0, 5))
    ego = scene.ego
    a = np.array([[x.x, x.y, x.yaw_rad, x.speed_mps, x.length, x.width] for x in scene.actors], dtype=np.float64)
    xy = a[:, :2] + horizon_s * a[:, 3:4] * np.stack([np.cos(a[:, 2]), np.sin(a[:, 2])], axis=-1)
    return np.column_stack([world_to_ego(xy, ego.xy, ego.yaw_rad), a[:, 2] - ego.yaw_rad, a[:, 4], a[:, 5]])


def box_distances(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(M, N) distance [m] from each of the points (M, 2) to each box (N, 5) [x, y, yaw, length,
    width], all in one frame; 0 inside a box."""
    d = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2) - boxes[None, :, :2]
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    along, across = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]   # in each box's frame
    return np.hypot(np.maximum(np.abs(along) - 0.5 * boxes[:, 3], 0.0),
                    np.maximum(np.abs(across) - 0.5 * boxes[:, 4], 0.0))


def nearest_actor(point_ego: np.ndarray, boxes: np.ndarray) -> tuple[int | None, float]:
    """(index, distance [m]) of the box (N, 5), ego frame, nearest to an ego-frame point (0 inside
    it); (None, inf) with no box."""
    if len(boxes) == 0:
        return None, float("inf")
    dist = box_distances(point_ego, boxes)[0]
    k = int(np.argmin(dist))
    return k, float(dist[k])


def in_map(boxes: np.ndarray) -> np.ndarray:
    """(N,) bool: the ego-frame boxes (N, 5) that touch the density map's area (GRID_AHEAD_M -
    GRID_SIZE x CELL_M to GRID_AHEAD_M ahead, GRID_HALF_WIDTH_M each side): what the model can see."""
    r = 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
    x, y = boxes[:, 0], boxes[:, 1]
    return ((x + r > GRID_AHEAD_M - GRID_SIZE * CELL_M) & (x - r < GRID_AHEAD_M)
            & (np.abs(y) - r < GRID_HALF_WIDTH_M))


def collision_cause(detail: str, ego_speed_mps: float, in_map_s: float | None, seen_s: float | None) -> str:
    """The cause (one of COLLISION_CAUSES, module docstring) of a collision with the actor or
    building named by `detail` (world/infractions.py), from the ego's speed at the collision and
    how long [s] before it the actor had been in the density map's area and in the controller's
    tracks (None: not in the last LOOKBACK_S)."""
    if detail.startswith("building"):
        return "building"
    if ego_speed_mps < STANDING_MPS:
        return "ego standing"
    if seen_s is not None and seen_s >= REACT_S:
        return "seen"
    if in_map_s is not None and in_map_s >= REACT_S:
        return "missed"
    return "outside the map"


def blocks_path(record: StepRecord, boxes: list[np.ndarray], ego_length: float = EGO_LENGTH_M,
                ego_width: float = EGO_WIDTH_M) -> bool:
    """Whether any of the boxes (each (1, 5), ego frame) stops the ego's sweep along the record's waypoints."""
    free, path_end = _sweep(record, boxes, ego_length, ego_width)
    return min(free) < path_end


def classify_step(record: StepRecord, scene: Scene, blocker: int | None,
                  sign_served_recently: bool = False) -> tuple[str, str | None]:
    """(category, kind of the blocking object or None) of one control step (module docstring).

    record: the controller's record after `act` (stop_reason, forced_forward, v_plan set);
    scene: the world at this step; blocker: `blocking_object(record)` of its perception step;
    sign_served_recently: the world had an unserved stop sign ahead within SIGN_MEMORY_S.
    """
    if record.forced_forward:
        return "pushed", None
    traffic = scene.ego_traffic
    if record.stop_reason == "light":
        return ("light: red" if traffic.light_state in (RED, YELLOW) else "light: misread"), None
    if record.stop_reason == "stop_sign":
        return ("stop sign" if traffic.stop_sign_ahead or sign_served_recently else "stop sign: misread"), None
    if blocker is None:
        return ("held: no object" if record.plan_reason is not None else "driving"), None
    if record.plan_reason is None and record.v_plan >= HELD_FRACTION * record.v_route:
        return "driving", None
    fc = record.forecast
    kind = KIND_NAMES[int(fc.kinds[blocker])] if len(fc.kinds) > blocker else None
    now = true_boxes(scene)
    k, dist = nearest_actor(fc.now[blocker, :2], now)
    if dist > REAL_WITHIN_M:
        return "object: phantom", kind
    truth = [now[k:k + 1]] + [true_boxes(scene, h)[k:k + 1] for h in SAFE_HORIZONS_S]
    return ("object: real" if blocks_path(record, truth) else "object: misplaced"), kind


class TimeMeter:
    """The categories of one drive, a control step at a time: pass `meter.on_step` to
    `runner.run_route(..., on_step=...)` (it runs after the agent's step, before the world's).

    agent: an agent with the safety controller (agents "interfuser", "interfuser-waypoints",
    "interfuser-objects", "oracle"); its controller's last record is read at every step.
    seconds: {category: s} in CATEGORIES' order; objects: {"real vehicle": s, ...};
    collisions: one dict per collision (t_s, kind, detail, cause, ego speed, in_map_s, seen_s).
    """

    def __init__(self, agent) -> None:
        self.controller = getattr(agent, "controller", None)
        if self.controller is None or not hasattr(self.controller, "last_record"):
            raise ValueError(f"{type(agent).__name__} has no safety controller to read; use the agents "
                             "interfuser, interfuser-waypoints, interfuser-objects or oracle")
        self.seconds = dict.fromkeys(CATEGORIES, 0.0)
        self.objects: dict[str, float] = {}
        self._perception_t: float | None = None
        self._blocker: int | None = None
        self._sign_t = -np.inf
        self._missed_green = False   # the light rule held the car through a green since it last drove
        self.collisions: list[dict] = []
        self._history: dict[int, list[tuple[float, bool, bool]]] = {}   # actor id -> [(t, in map, tracked)]
        self._events_seen = 0

    def on_step(self, world, obs, control) -> None:
        rec = self.controller.last_record
        if rec is None:
            return
        new_perception = self._perception_t != rec.t_s   # a new forecast to sweep and to watch
        if new_perception:
            self._perception_t = rec.t_s
            self._blocker = blocking_object(rec, self.controller.ego_length, self.controller.ego_width)
        scene = world.scene()
        if new_perception:
            self._watch(rec, scene)
        self._attribute_collisions(world, scene)
        if scene.ego_traffic.stop_sign_ahead:
            self._sign_t = scene.t_s
        category, kind = classify_step(rec, scene, self._blocker, scene.t_s - self._sign_t <= SIGN_MEMORY_S)
        if category == "light: misread":
            self._missed_green = True
        elif category == "light: red" and self._missed_green:
            category = "light: misread"
        elif category == "driving":
            self._missed_green = False
        self.seconds[category] += DT_S
        if kind is not None:
            key = f"{category.split(': ')[1]} {kind}"
            self.objects[key] = self.objects.get(key, 0.0) + DT_S

    def _watch(self, record: StepRecord, scene: Scene) -> None:
        """At a perception step: for each true actor near the ego, whether it is in the map's area
        and in the controller's tracks (a track centre within REAL_WITHIN_M of its true box)."""
        boxes = true_boxes(scene)
        near = np.flatnonzero(np.abs(boxes[:, :2]).max(axis=1) < WATCH_RADIUS_M) if len(boxes) else []
        if len(near) == 0:
            return
        boxes = boxes[near]
        tracks = record.forecast.now[:, :2] if record.forecast is not None else np.zeros((0, 2))
        tracked = ((box_distances(tracks, boxes) <= REAL_WITHIN_M).any(axis=0) if len(tracks)
                   else np.zeros(len(boxes), dtype=bool))
        inside = in_map(boxes)
        for i, k in enumerate(near):
            h = self._history.setdefault(scene.actors[k].actor_id, [])
            h.append((scene.t_s, bool(inside[i]), bool(tracked[i])))
            while h[0][0] < scene.t_s - LOOKBACK_S:
                h.pop(0)
        for aid in [a for a, h in self._history.items() if h[-1][0] < scene.t_s - LOOKBACK_S]:
            del self._history[aid]

    def _attribute_collisions(self, world, scene: Scene) -> None:
        """Give each collision the world has counted since the last step its cause (module docstring;
        the world counts it in its step after this call, so a collision in a drive's very last step
        goes unattributed)."""
        events = world.tracker.events
        for ev in events[self._events_seen:]:
            if not ev.kind.startswith("collision"):
                continue
            words = ev.detail.split()   # "car 9", "pedestrian 12", "building 4" (world/infractions.py)
            actor = int(words[-1]) if words and words[-1].isdigit() and words[0] != "building" else None
            h = self._history.get(actor, []) if actor is not None else []
            first_in = next((t for t, inside, _ in h if inside), None)
            first_seen = next((t for t, _, seen in h if seen), None)
            in_map_s = None if first_in is None else round(ev.t_s - first_in, 2)
            seen_s = None if first_seen is None else round(ev.t_s - first_seen, 2)
            speed = float(scene.ego.speed_mps)
            self.collisions.append({"t_s": ev.t_s, "kind": ev.kind, "detail": ev.detail,
                                    "cause": collision_cause(ev.detail, speed, in_map_s, seen_s),
                                    "ego_speed_mps": round(speed, 2), "in_map_s": in_map_s, "seen_s": seen_s})
        self._events_seen = len(events)

    def summary(self) -> dict:
        """{"seconds": {category: s}, "objects": {...}, "collisions": [...]}, rounded to 0.01 s."""
        return {"seconds": {k: round(v, 2) for k, v in self.seconds.items()},
                "objects": {k: round(v, 2) for k, v in sorted(self.objects.items())},
                "collisions": list(self.collisions)}


def report(results: list[dict], agent: str, town: str, weather: str, agent_options: dict | None = None) -> dict:
    """The time budget of an evaluation: `evaluate`'s per-route results, each with its "time_budget"
    (`TimeMeter.summary`), as {"runs": [{"route", "seed", "seconds", "objects", "metrics"}], "total_s",
    "objects_s", ...}: what `markdown` and `viz.plot_time_budget` read. A run's "metrics" keeps
    only its scores (the events stay in the evaluation's results.json)."""
    missing = [f"{r.get('route')} seed {r.get('seed')}" for r in results if "time_budget" not in r]
    if missing:
        raise ValueError(f"no time budget in the results of {', '.join(missing)}: evaluate with time_budget=True "
                         "(CLI: --time-budget)")
    runs = [{"route": r["route"], "seed": r["seed"], **r["time_budget"],
             "metrics": {k: r[k] for k in RUN_SCORES if k in r}} for r in results]
    total = {k: round(sum(r["seconds"][k] for r in runs), 2) for k in CATEGORIES}
    objects: dict[str, float] = {}
    for r in runs:
        for k, v in r["objects"].items():
            objects[k] = round(objects.get(k, 0.0) + v, 2)
    out = {"agent": agent, "agent_options": dict(agent_options or {}), "town": town, "weather": weather,
           "seeds": sorted({r["seed"] for r in runs}), "routes": list(dict.fromkeys(r["route"] for r in runs)),
           "runs": runs, "total_s": total, "objects_s": dict(sorted(objects.items()))}
    if all("collisions" in r for r in runs):   # (budgets measured before collisions had causes have none)
        out["collision_causes"] = {c: sum(x["cause"] == c for r in runs for x in r["collisions"])
                                   for c in COLLISION_CAUSES}
    return out


def markdown(report: dict) -> str:
    """One row per (route, seed): seconds per category, the end reason, DS and RC; then the totals."""
    head = "| route | seed | " + " | ".join(CATEGORIES) + " | end | DS | RC |"
    lines = [head, "| --- | ---: | " + " | ".join("---:" for _ in CATEGORIES) + " | --- | ---: | ---: |"]
    for r in report["runs"]:
        m = r["metrics"]
        lines.append(f"| {r['route']} | {r['seed']} | " + " | ".join(f"{r['seconds'][k]:.0f}" for k in CATEGORIES)
                     + f" | {m.get('end_reason')} | {m['DS']:.1f} | {m['RC']:.1f} |")
    total = report["total_s"]
    whole = sum(total.values()) or 1.0
    shares = [f"**{total[k]:.0f}** ({100 * total[k] / whole:.0f} %)" for k in CATEGORIES]
    lines.append("| **all** | | " + " | ".join(shares) + " | | | |")
    lines += ["", "Seconds of simulated time held back by objects, by the kind the detector gave them: "
              + (", ".join(f"{k} {v:.0f} s" for k, v in report["objects_s"].items()) or "none") + ".", ""]
    if "collision_causes" in report:
        causes = ", ".join(f"{k} {v}" for k, v in report["collision_causes"].items() if v)
        lines += [f"Collisions by cause: {causes or 'none'}.", ""]
    options = f" {report['agent_options']}" if report["agent_options"] else ""
    lines.append(f"Agent {report['agent']}{options}, {report['town']}, weather {report['weather']}. "
                 "Categories: interfuser_lite/driving/time_budget.py.")
    return "\n".join(lines) + "\n"
