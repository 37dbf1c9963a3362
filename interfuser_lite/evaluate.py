"""Closed-loop evaluation: drive agents on routes and tabulate leaderboard metrics.

CLI:
    python -m interfuser_lite drive --town town05 --route short-00 --agent expert --seed 0 --out DIR
        -> one JSON line of metrics; DIR/metrics.json, DIR/drive.gif, DIR/last_frame.png
    python -m interfuser_lite evaluate --agent expert --town town05 --routes short --seeds 0,1,2 --out DIR
        -> DIR/results.json, DIR/results.md (the paper's table layout)

Agents come from the `AGENTS` registry (name -> factory(DrivingConfig) -> Agent); other modules
add theirs with `register_agent(name, factory)`. The driving options of `drive` and `evaluate`
(controller, safety factor, checkpoint, ...) are the fields of `driving.config.DrivingConfig`,
generated from it (`options.add_options`); the expert and naive agents drive without them.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Callable

from tqdm.auto import tqdm

from interfuser_lite import atomic, fast_mode
from interfuser_lite.driving.agent import InterFuserAgent
from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.lockstep import run_routes_lockstep
from interfuser_lite.options import add_options, cli_values
from interfuser_lite.world.agent_api import BOTH, SENSORS, Agent
from interfuser_lite.world.expert import ExpertAgent, NaiveAgent
from interfuser_lite.world.metrics import aggregate
from interfuser_lite.world.routes import make_route, route_names
from interfuser_lite.world.runner import RouteResult, run_route
from interfuser_lite.world.town_builder import load_town
from interfuser_lite.world.weather import get_weather

GIF_EVERY_STEPS = 10      # one animation frame per 0.5 s of simulated time
TABLE_COLUMNS = [("DS", "DS"), ("RC", "RC"), ("IS", "IS"),
                 ("collision_static_per_km", "Coll. static"), ("collision_pedestrian_per_km", "Coll. pedestrian"),
                 ("collision_vehicle_per_km", "Coll. vehicle"), ("red_light_per_km", "Red light"),
                 ("agent_blocked_per_km", "Agent blocked")]   # the paper's Tables 2 and 3 (reproduce/paper.py)
# evaluate's tables add stop signs and the share of the route off its lanes (it multiplies IS).
RESULTS_COLUMNS = TABLE_COLUMNS + [("stop_sign_per_km", "Stop sign"), ("outside_pct", "Outside lanes (%)")]


def _learned_agent(perception: str) -> Callable[[DrivingConfig], Agent]:
    """The factory of an InterFuserAgent that runs the model (sensor observations): perception
    "model", or a diagnosis mix of learned and true perception (agent.py): model waypoints + true
    objects and traffic ("model-waypoints"), true waypoints + model objects and traffic ("model-objects")."""
    def factory(driving: DrivingConfig) -> Agent:
        import cv2
        import torch

        if driving.threads is not None:   # process-wide: every forward of this process (DrivingConfig.threads)
            torch.set_num_threads(driving.threads)
            # OpenCV's pool too (the sensors' and crops' resizes and blends: the same pixels with any
            # count): its second thread cost about 5% more CPU a frame here, and a core the budget gave
            # another worker (benchmarks/closed_loop.py)
            cv2.setNumThreads(driving.threads)
        return InterFuserAgent(perception, driving)
    return factory


def _oracle_agent(driving: DrivingConfig) -> Agent:
    """InterFuserAgent with ground-truth perception (density map, traffic, route waypoints)."""
    return InterFuserAgent("oracle", driving)


def _expert_agent(driving: DrivingConfig) -> Agent:
    """The privileged expert that makes the data sets (world/expert.py); it has no safety controller
    to configure, so the driving config does not reach it."""
    return ExpertAgent()


def _naive_agent(driving: DrivingConfig) -> Agent:
    """The lane-following baseline that ignores every other road user (world/expert.py); the driving
    config does not reach it."""
    return NaiveAgent()


AGENTS: dict[str, Callable[[DrivingConfig], Agent]] = {
    "expert": _expert_agent,
    "naive": _naive_agent,
    "interfuser": _learned_agent("model"),
    "oracle": _oracle_agent,
    "interfuser-waypoints": _learned_agent("model-waypoints"),   # diagnosis: model waypoints, true objects
    "interfuser-objects": _learned_agent("model-objects"),       # diagnosis: true waypoints, model objects
}


def register_agent(name: str, factory: Callable[[DrivingConfig], Agent]) -> None:
    """Add an agent to the registry: factory(driving: DrivingConfig) -> Agent."""
    AGENTS[name] = factory


def make_agent(name: str, driving: DrivingConfig = DrivingConfig()) -> Agent:
    """The agent called `name`, driving with `driving`; unknown names raise ValueError listing the valid ones."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(sorted(AGENTS))}")
    return AGENTS[name](driving)


def sensor_rig_for(agent: Agent):
    """The sensor rig `run_route` needs for this agent: None for a privileged agent, else a `SensorRig`
    that renders only at the steps the agent will perceive (`wants_sensors`). For notebooks and scripts
    that call `run_route` themselves."""
    if getattr(agent, "observation_kind", None) not in (SENSORS, BOTH):
        return None
    from interfuser_lite.preprocess import get_preset
    from interfuser_lite.sensors import SensorRig

    height, width = get_preset(getattr(agent, "preset", "lite")).camera_hw   # the cameras its checkpoint saw
    rig = SensorRig(width=width, height=height)
    wants = getattr(agent, "wants_sensors", None)  # agents that perceive below 20 Hz say when
    return rig if wants is None else _OnDemandRig(rig, wants)


class _OnDemandRig:
    """Renders only at the steps the agent will perceive (InterFuserAgent: 10 Hz), and hands
    back the last frame in between (the agent reuses its last outputs there): half the cost."""

    def __init__(self, rig, wants_sensors: Callable[[float], bool]):
        self.rig, self.wants, self.last = rig, wants_sensors, None

    def __call__(self, scene):
        if self.last is None or self.wants(scene.t_s):
            self.last = self.rig(scene)
        return self.last


def resolve_routes(town: str, routes: str) -> list[str]:
    """"short", "long", "all" or a comma list of names -> validated route names."""
    load_town(town)
    if routes in ("short", "long"):
        return route_names(town, routes)
    if routes == "all":
        return route_names(town, "short") + route_names(town, "long")
    names = [r.strip() for r in routes.split(",") if r.strip()]
    for n in names:
        make_route(town, n, 0)   # raises with the valid names
    return names


def parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--seeds must be comma-separated integers like 0,1,2, got {text!r}") from None
    if not seeds:
        raise ValueError("--seeds is empty; give e.g. 0,1,2")
    return seeds


def drive(town: str, route: str, agent_name: str, seed: int = 0, out: str | Path | None = None,
          weather: str = "clear_noon", events: bool = True, animate: bool = True,
          gif_every: int = GIF_EVERY_STEPS, driving: DrivingConfig = DrivingConfig(),
          mind_map: bool = False, max_steps: int | None = None, progress: bool = False) -> RouteResult:
    """Run one route; with `out`, write metrics.json, drive.gif and last_frame.png there.

    driving: how an agent with the safety controller drives (`DrivingConfig`).
    mind_map: also write mind_map.gif, the safety mind map every `gif_every` steps (agents
    that keep `records`: interfuser, oracle; beside the camera views for interfuser).
    max_steps: stop early (smoke tests); the metrics are then those of the partial drive.
    progress: a tqdm bar over the route's metres (the CLI shows it).
    """
    load_town(town)
    make_route(town, route, seed)
    get_weather(weather)
    if mind_map:
        driving = replace(driving, keep_records=True, keep_views=True, views_every=gif_every)
    agent = make_agent(agent_name, driving)
    scenes = []
    bar = tqdm(total=round(make_route(town, route, seed).length_m), unit="m", desc=f"drive {town} {route}",
               disable=not progress)

    def on_step(world, obs, control) -> None:
        if animate and out is not None and world.steps % gif_every == 0:
            scenes.append(obs.scene if obs.scene is not None else world.scene())
        if world.steps % 20 == 0:   # once a simulated second
            bar.update(max(0, min(round(world.ego_s), bar.total) - bar.n))

    try:
        result = run_route(town, route, agent, seed, weather, sensor_rig=sensor_rig_for(agent), on_step=on_step,
                           events=events, max_steps=max_steps)
    finally:
        bar.close()
    result.metrics["agent"] = agent_name
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "metrics.json", json.dumps(result.metrics, indent=2))
        if animate and scenes:
            from interfuser_lite import viz

            viz.animate_drive(scenes, out / "drive.gif")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(6, 6))
            m = result.metrics
            viz.draw_topdown(scenes[-1], ax, title=f"{town} {route} seed {seed} {agent_name}: DS {m['DS']:.1f} "
                                                   f"RC {m['RC']:.1f} IS {m['IS']:.2f} ({m['end_reason']})")
            viz.save_figure(fig, out / "last_frame.png")
            plt.close(fig)
        if mind_map:
            records = getattr(agent, "records", None)
            if not records:
                raise ValueError(f"agent {agent_name!r} keeps no controller records; --mind-map needs "
                                 "--agent interfuser or --agent oracle")
            from interfuser_lite import viz

            views = getattr(agent, "views", None)
            viz.animate_mind_map(records, out / "mind_map.gif", views=views or None, every=gif_every)
    return result


def evaluate_routes(agent_name: str, town: str = "town05", routes: str = "short", seeds: list[int] | None = None,
             out: str | Path | None = None, weather: str = "clear_noon", events: bool = True,
             max_routes: int | None = None, driving: DrivingConfig = DrivingConfig(), progress: bool = True,
             max_steps: int | None = None, workers: int = 1, time_budget: bool = False, lockstep: int = 1) -> dict:
    """Every (route, seed): per-route metrics and the aggregate (see world/metrics.py).

    driving: how an agent with the safety controller drives (`DrivingConfig`).
    workers > 1 runs routes in that many processes (same results, in the same order: every
    route is deterministic on its own). time_budget: also measure where each route's time goes
    (`time_budget.TimeMeter`, agents with the safety controller): each result gets a
    "time_budget", the report its totals "time_budget_s" and "collision_causes", and `out` also
    gets time_budget.json, .md and .png. lockstep > 1 (learned agents): that many routes of a process
    driven together, their perception in one batch (lockstep.py; 1: each alone, batch 1).

    Returns {"agent", "town", "routes", "seeds", "weather", "aggregate", "results"} and, with
    `out`, writes results.json and results.md there.
    """
    names = resolve_routes(town, routes)
    if max_routes is None and fast_mode():
        max_routes = 2
    if max_routes is not None:
        names = names[:max_routes]
    seeds = [0, 1, 2] if seeds is None else list(seeds)
    get_weather(weather)
    agent = make_agent(agent_name, driving)   # validate before the long loop
    if not (isinstance(lockstep, int) and lockstep >= 1) or lockstep > 1 and getattr(agent, "model", None) is None:
        raise ValueError(f"--lockstep must be a whole number >= 1, and > 1 only for an agent with a model "
                         f"(interfuser, interfuser-waypoints, interfuser-objects); got {lockstep!r} for {agent_name}")
    jobs = [(agent_name, driving, town, name, seed, weather, events, max_steps, time_budget)
            for seed in seeds for name in names]
    groups = [jobs[i : i + lockstep] for i in range(0, len(jobs), lockstep)]
    bar = dict(total=len(groups), desc=f"evaluate {agent_name}" + (f" ({lockstep} routes a batch)" if lockstep > 1
                                                                     else ""), disable=not progress)
    if workers > 1 and len(groups) > 1:
        import multiprocessing as mp

        # fork: workers inherit the registry (and any agents registered at run time)
        with mp.get_context("fork").Pool(min(workers, len(groups))) as pool:
            results = [m for group in tqdm(pool.imap(_run_group, groups), **bar) for m in group]
    else:
        results = [m for group in tqdm(groups, **bar) for m in _run_group(group)]
    label = row_label(agent_name, driving)
    report = {"agent": agent_name, "label": label, "town": town, "routes": names, "seeds": seeds, "weather": weather,
              "events": events, "aggregate": aggregate(results), "results": results}
    if time_budget:
        from interfuser_lite.driving.time_budget import report as budget_report

        budget = budget_report(results, label, town, weather)
        report["time_budget_s"] = budget["total_s"]                       # seconds per category
        report["collision_causes"] = budget["collision_causes"]           # collisions per cause
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "results.json", json.dumps(report, indent=2))
        atomic.write_text(out / "results.md", results_table([report]))
        if time_budget:
            write_time_budget(report, out)
    return report


def row_label(agent_name: str, driving: DrivingConfig) -> str:
    """The agent's row in the tables: with the safety controller, its speed rule and the options that
    change how it drives, e.g. "oracle (lp, no deadlock timeouts)"; else the name."""
    if agent_name not in ("interfuser", "oracle"):
        return agent_name
    extras = [driving.controller]
    if not driving.deadlock_timeouts:
        extras.append("no deadlock timeouts")
    if driving.curve_lat_acc is not None:
        extras.append(f"curve limit {driving.curve_lat_acc:g} m/s²")
    return f"{agent_name} ({', '.join(extras)})"


def write_time_budget(report: dict, out: str | Path) -> dict:
    """time_budget.json, time_budget.md and time_budget.png of an evaluation made with time_budget=True."""
    from interfuser_lite import viz
    from interfuser_lite.driving import time_budget as tb

    budget = tb.report(report["results"], report.get("label", report["agent"]), report["town"], report["weather"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "time_budget.json", json.dumps(budget, indent=1))
    atomic.write_text(out / "time_budget.md", tb.markdown(budget))
    viz.plot_time_budget(budget, out / "time_budget.png")
    return budget


def run_one(agent_name: str, driving: DrivingConfig, town: str, route: str, seed: int, weather: str,
            events: bool = True, max_steps: int | None = None, time_budget: bool = False) -> dict:
    """One (route, seed) with a fresh agent: the route's metrics (world/metrics.py), with
    time_budget also its "time_budget" (`time_budget.TimeMeter.summary`). What `evaluate` and
    `reproduce` run in each worker process (reproduce's jobs store the config as a dict:
    `DrivingConfig.from_options`)."""
    agent = make_agent(agent_name, driving)
    meter = None
    if time_budget:
        from interfuser_lite.driving.time_budget import TimeMeter

        meter = TimeMeter(agent)
    r = run_route(town, route, agent, seed, weather, sensor_rig=sensor_rig_for(agent), events=events,
                  max_steps=max_steps, on_step=None if meter is None else meter.on_step)
    return r.metrics if meter is None else {**r.metrics, "time_budget": meter.summary()}


def _run_group(jobs: list[tuple]) -> list[dict]:
    """The metrics of a group of run_one job tuples (one argument, for Pool.imap): one job alone
    (`run_one`, batch 1), several in lockstep, perception batched (lockstep.py)."""
    if len(jobs) == 1:
        return [run_one(*jobs[0])]
    from interfuser_lite.driving.time_budget import TimeMeter

    agent_name, driving, town, _, _, weather, events, max_steps, time_budget = jobs[0]
    agents = [make_agent(agent_name, driving) for _ in jobs]
    meters = [TimeMeter(a) if time_budget else None for a in agents]
    results = run_routes_lockstep(town, [(job[3], job[4]) for job in jobs], agents, [sensor_rig_for(a) for a in agents],
                                  weather, events, max_steps, [m and m.on_step for m in meters])
    return [r.metrics if m is None else {**r.metrics, "time_budget": m.summary()} for r, m in zip(results, meters)]


def results_table(reports: list[dict]) -> str:
    """Markdown table in the paper's layout: DS, RC, IS, then infractions per km and the share of
    the route driven outside its lanes (mean +- std over seeds)."""
    head = "| Agent | " + " | ".join(title for _k, title in RESULTS_COLUMNS) + " |"
    sep = "| --- | " + " | ".join("---:" for _ in RESULTS_COLUMNS) + " |"
    lines = [head, sep]
    for rep in reports:
        # from the per-route results when the report has them: a report written before a column
        # existed still fills it
        agg = aggregate(rep["results"]) if rep.get("results") else rep["aggregate"]
        mean, std = agg["mean"], agg["std"]
        cells = []
        for key, _title in RESULTS_COLUMNS:
            digits = 2 if key in ("IS",) or key.endswith("_per_km") else 1
            cells.append(f"{mean[key]:.{digits}f} ± {std[key]:.{digits}f}")
        lines.append(f"| {rep.get('label', rep['agent'])} | " + " | ".join(cells) + " |")
    r0 = reports[0]
    lines.append("")
    lines.append(f"{r0['town']}, routes {', '.join(r0['routes'])}; seeds {', '.join(map(str, r0['seeds']))}; "
                 f"weather {r0['weather']}; adversarial events {'on' if r0['events'] else 'off'}. "
                 "DS, RC in %, IS in [0, 1]; infractions per km driven; outside lanes: % of the route "
                 "length driven with the centre off its lane (IS is multiplied by 1 - that share); "
                 "mean ± std over seeds.")
    return "\n".join(lines) + "\n"


# ---- CLI ----------------------------------------------------------------------------------
def driving_from_args(args: argparse.Namespace) -> DrivingConfig:
    """The DrivingConfig of parsed drive / evaluate options (a bad value: one ValueError naming it)."""
    return DrivingConfig(**cli_values(args, DrivingConfig))


def _cmd_drive(args: argparse.Namespace) -> int:
    result = drive(args.town, args.route, args.agent, args.seed, args.out, args.weather, not args.no_events,
                   animate=not args.no_animation, driving=driving_from_args(args), mind_map=args.mind_map,
                   max_steps=args.max_steps, progress=True)
    m = result.metrics
    print(json.dumps({k: m[k] for k in ("town", "route", "seed", "agent", "DS", "RC", "IS", "end_reason",
                                         "duration_s", "completed_m")}
                     | {"infractions": len(m["events"]), "adversarial_events": len(m.get("adversarial_events", [])),
                        "out": str(args.out)}))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    rep = evaluate_routes(args.agent, args.town, args.routes, parse_seeds(args.seeds), args.out, args.weather,
                   not args.no_events, args.max_routes, driving=driving_from_args(args),
                   max_steps=args.max_steps, workers=args.workers, time_budget=args.time_budget,
                   lockstep=args.lockstep)
    print(results_table([rep]))
    if args.time_budget:
        whole = sum(rep["time_budget_s"].values()) or 1.0
        print("time budget:", json.dumps({k: round(v / whole, 3) for k, v in rep["time_budget_s"].items()}))
        print("collisions by cause:", json.dumps(rep["collision_causes"]))
    return 0


def _choices_help() -> dict[str, str]:
    """The valid values of the drive / evaluate options, for --help."""
    from interfuser_lite.world.towns import TEST_TOWNS, TOWNS
    from interfuser_lite.world.weather import TEST_WEATHERS, WEATHERS

    held_out = lambda names, test: ", ".join(f"{n} (held out)" if n in test else n for n in names)  # noqa: E731
    return {"town": held_out(TOWNS, TEST_TOWNS), "weather": held_out(WEATHERS, TEST_WEATHERS),
            "agent": ", ".join(sorted(AGENTS)),
            "route": "short-00 ... short-09 and long-00 ... long-09 (town05; the train towns have short-00 ... "
                     "short-19)"}


def _add_world_options(p: argparse.ArgumentParser, c: dict[str, str], out: str) -> None:
    """The options drive and evaluate share: agent, town, weather, output folder, events."""
    p.add_argument("--agent", default="expert", metavar="AGENT", help=f"one of: {c['agent']}")
    p.add_argument("--town", default="town05", metavar="TOWN", help=f"one of: {c['town']}")
    p.add_argument("--weather", default="clear_noon", metavar="WEATHER", help=f"one of: {c['weather']}")
    p.add_argument("--out", default=out, help="output folder")
    p.add_argument("--no-events", action="store_true", help="disable the adversarial events")


def add_commands(subparsers) -> None:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    c = _choices_help()
    p = subparsers.add_parser("drive", help="drive one route; write metrics.json, drive.gif, last_frame.png",
                              formatter_class=fmt, description="Drive one route with one agent and write "
                              "OUT/metrics.json (leaderboard metrics and events), OUT/drive.gif and "
                              "OUT/last_frame.png. Example: python -m interfuser_lite drive --town town05 "
                              "--route short-00 --agent interfuser --mind-map --out runs/mind")
    _add_world_options(p, c, out="runs/drive")
    p.add_argument("--route", default="short-00", metavar="ROUTE", help=c["route"])
    p.add_argument("--seed", type=int, default=0, help="traffic and event details")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF and PNG")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many 1/20 s steps (None: "
                                                               "the whole route)")
    p.add_argument("--mind-map", action="store_true", help="also write mind_map.gif (interfuser / oracle agents)")
    add_options(DrivingConfig, {None: p})
    p.set_defaults(func=_cmd_drive)
    q = subparsers.add_parser("evaluate", help="evaluate an agent on a route set over seeds (the paper's tables)",
                              formatter_class=fmt, description="Drive every route of a set for every seed and "
                              "write OUT/results.json (per route and seed) and OUT/results.md (mean +- std over "
                              "seeds, the paper's layout). Example: python -m interfuser_lite evaluate --agent "
                              "oracle --controller lp --town town05 --routes short --seeds 0,1,2 --workers 2")
    _add_world_options(q, c, out="runs/evaluate")
    q.add_argument("--routes", default="short", help="short, long, all, or a comma list of route names")
    q.add_argument("--seeds", default="0,1,2", help="comma list of seeds")
    q.add_argument("--max-routes", type=int, default=None, help="only the first N routes (None: all)")
    q.add_argument("--max-steps", type=int, default=None, help="stop each route after this many steps (None: "
                                                               "the whole route)")
    q.add_argument("--workers", type=int, default=1, help="routes run in parallel processes")
    q.add_argument("--lockstep", type=int, default=1, help="learned agents: routes a process drives together, their "
                   "perception in one batch (about 1.6x less model CPU a frame at 8; floating-point sums in another "
                   "order; lockstep.py); 1: each route alone, batch 1")
    q.add_argument("--time-budget", action="store_true",
                   help="also measure where each route's time goes (red lights, misread lights, stop signs, real, "
                        "misplaced or phantom objects, driving) against the world's truth: OUT/time_budget.json|md|png "
                        "(interfuser and oracle agents; time_budget.py)")
    add_options(DrivingConfig, {None: q})
    q.set_defaults(func=_cmd_evaluate)
