"""InterFuserAgent (agent.py): the seam, the 10 Hz / 20 Hz rates, oracle and model perception."""
from __future__ import annotations

import numpy as np
import pytest

from interfuser_lite.driving.agent import InterFuserAgent
from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.world.agent_api import PRIVILEGED, SENSORS, Control, Observation


def sensor_obs(k: int, rng: np.random.Generator) -> Observation:
    sensors = {key: rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)
               for key in ("rgb_front", "rgb_left", "rgb_right")}
    sensors["lidar"] = np.column_stack([rng.uniform(-30, 30, (2000, 2)), rng.uniform(-0.3, 2, 2000),
                                        rng.uniform(0, 1, 2000)]).astype(np.float32)
    return Observation(0.05 * k, 3.0, 0.1, np.array([1.0 + 0.15 * k, 2.0]), np.array([[50.0, 5.0]]), None, sensors)


def test_model_agent_runs_perception_at_10hz_and_control_at_20hz():
    torch = pytest.importorskip("torch")
    from interfuser_lite.model import PRESETS, InterFuserLite

    torch.manual_seed(0)
    torch.set_num_threads(1)
    agent = InterFuserAgent(perception="model", driving=DrivingConfig(keep_records=True, keep_views=True),
                            model=InterFuserLite(PRESETS["lite"]))
    assert agent.observation_kind == SENSORS
    calls = []
    original = agent.perceive_model
    agent.perceive_model = lambda obs, *given: calls.append(obs.t_s) or original(obs, *given)
    rng = np.random.default_rng(0)
    agent.reset(None)
    for k in range(6):
        c = agent.run_step(sensor_obs(k, rng))
        assert isinstance(c, Control) and -1 <= c.steer <= 1 and 0 <= c.throttle <= 1 and 0 <= c.brake <= 1
    assert np.allclose(calls, [0.0, 0.1, 0.2])
    assert len(agent.records) == 6 and agent.views[0]["front"].shape == (3, 112, 112)
    rec = agent.records[-1]
    assert rec.waypoints.shape == (10, 2) and rec.traffic.shape == (3,) and np.isfinite(rec.s_prime).all()


def test_model_agent_needs_sensors_and_a_checkpoint():
    pytest.importorskip("torch")
    from interfuser_lite.model import PRESETS, InterFuserLite

    model = InterFuserLite(PRESETS["lite"])
    agent = InterFuserAgent(perception="model", model=model)
    with pytest.raises(ValueError, match="sensor"):
        agent.run_step(Observation(0.0, 0.0, 0.0, np.zeros(2), np.zeros((1, 2)), None, None))
    with pytest.raises(FileNotFoundError):
        InterFuserAgent(perception="model", driving=DrivingConfig(checkpoint="/nonexistent/model.pt"))
    with pytest.raises(ValueError, match="not both"):
        InterFuserAgent(perception="model", driving=DrivingConfig(checkpoint="runs/x.pt"), model=model)


def test_bad_perception_raises():
    with pytest.raises(ValueError, match="perception must be one of"):
        InterFuserAgent(perception="lidar")


def test_the_driving_config_reaches_the_controller():
    """Every setting of the DrivingConfig arrives in the controller as given (none overwritten)."""
    driving = DrivingConfig(controller="reference", safety_factor=1.5, lp_form="consistent", lp_solver="cvxpy",
                            deadlock_timeouts=False, curve_lat_acc=2.0)
    ctl = InterFuserAgent(perception="oracle", driving=driving).controller
    assert ctl.speed_rule == "reference" and ctl.timeouts is None
    assert ctl.cfg.lp_form == "consistent" and ctl.cfg.lp_solver == "cvxpy"
    assert ctl.cfg.s_bar_m == pytest.approx(3.0) and ctl.params.v_max == pytest.approx(6.5 / 1.5)
    assert ctl.cfg.curve_lat_acc_mps2 == 2.0 and ctl.cfg.curve_limit_lp


def test_oracle_agent_smoke_drive():
    """A short closed-loop drive in the held-out town: it moves along the route without infractions."""
    from interfuser_lite.world.runner import run_route

    agent = InterFuserAgent(perception="oracle", driving=DrivingConfig(keep_records=True))
    assert agent.observation_kind == PRIVILEGED
    result = run_route("town05", "short-00", agent, seed=0, max_steps=300)
    assert result.metrics["completed_m"] > 40.0
    assert result.metrics["events"] == []
    assert len(agent.records) == 300
    # perception at 10 Hz: the plan changes at most every second step
    t_plan = {id(r.detections) for r in agent.records}
    assert len(t_plan) <= 151


def test_cli_registers_interfuser_and_oracle_with_controller_options():
    from interfuser_lite.__main__ import build_parser
    from interfuser_lite.evaluate import driving_from_args, make_agent

    args = build_parser().parse_args(["drive", "--agent", "oracle", "--controller", "reference", "--mind-map",
                                      "--safety-factor", "1.5"])
    assert args.mind_map and args.controller == "reference"
    agent = make_agent("oracle", driving_from_args(args))
    assert isinstance(agent, InterFuserAgent) and agent.controller.speed_rule == "reference"
    assert agent.controller.cfg.s_bar_m == pytest.approx(3.0)
    args = build_parser().parse_args(["evaluate", "--agent", "interfuser", "--checkpoint", "/nonexistent.pt"])
    with pytest.raises(FileNotFoundError):
        make_agent("interfuser", driving_from_args(args))
    with pytest.raises(SystemExit):
        build_parser().parse_args(["evaluate", "--agent", "oracle", "--controller", "pid"])


def test_mind_map_figure_and_animation(tmp_path):
    """The safety mind map draws a record from a short oracle drive, with and without camera views."""
    import matplotlib.pyplot as plt

    from interfuser_lite import viz
    from interfuser_lite.world.runner import run_route

    agent = InterFuserAgent(perception="oracle", driving=DrivingConfig(keep_records=True))
    run_route("town05", "short-01", agent, seed=0, max_steps=40)
    rec = agent.records[-1]
    fig = viz.mind_map_figure(rec)
    assert len(fig.axes) == 1 and "PUSHED" not in fig.axes[0].get_title()
    plt.close(fig)
    from dataclasses import replace
    fig = viz.mind_map_figure(replace(rec, forced_forward=True))     # a deadlock timeout's push is shown
    assert "PUSHED (deadlock timeout)" in fig.axes[0].get_title()
    plt.close(fig)
    views = {"front": np.zeros((3, 112, 112), np.uint8), "left": np.zeros((3, 64, 64), np.uint8),
             "right": np.zeros((3, 64, 64), np.uint8), "focus": np.zeros((3, 64, 64), np.uint8)}
    fig = viz.mind_map_figure(rec, views)
    assert len(fig.axes) == 5
    plt.close(fig)
    path = viz.animate_mind_map(agent.records, tmp_path / "mind.gif", every=20)
    assert path.exists() and path.stat().st_size > 1000
    with pytest.raises(ValueError, match="record"):
        viz.animate_mind_map([], tmp_path / "empty.gif")


def test_on_demand_rig_renders_only_when_the_agent_perceives():
    from types import SimpleNamespace

    from interfuser_lite.evaluate import _OnDemandRig

    agent = InterFuserAgent(perception="oracle")
    rendered = []
    rig = _OnDemandRig(lambda scene: rendered.append(scene.t_s) or {"t": scene.t_s}, agent.wants_sensors)
    agent.reset(None)
    from interfuser_lite.world.runner import run_route

    run_route("town05", "short-00", agent, seed=0, max_steps=6,
              on_step=lambda world, obs, control: rig(SimpleNamespace(t_s=world.t_s + 0.05)))
    assert np.allclose(rendered, [0.05, 0.1, 0.2, 0.3])  # first call, then at the 10 Hz perception steps


def test_mixed_perception_takes_each_output_from_its_source():
    """Diagnosis mixes: model-waypoints = model waypoints + true objects/traffic; model-objects the reverse."""
    torch = pytest.importorskip("torch")
    from interfuser_lite.model import PRESETS, InterFuserLite
    from interfuser_lite.sensors import SensorRig
    from interfuser_lite.world.agent_api import BOTH
    from interfuser_lite.world.runner import observe
    from interfuser_lite.world.simulation import World

    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = InterFuserLite(PRESETS["lite"])
    world = World("town05", "short-00", seed=0)
    for _ in range(40):          # a few metres in, among traffic
        world.step(Control(0.0, 0.3, 0.0))
    outs = {}
    for perception in ("model", "oracle", "model-waypoints", "model-objects"):
        agent = InterFuserAgent(perception=perception, model=model)
        if perception.startswith("model-"):
            assert agent.observation_kind == BOTH
        obs = observe(world, agent, SensorRig(seed=0))
        outs[perception] = agent.perceive(obs)
    for k, (wp_src, obj_src) in {"model-waypoints": ("model", "oracle"), "model-objects": ("oracle", "model")}.items():
        wp, dens, traffic = outs[k]
        assert np.allclose(wp, outs[wp_src][0])
        assert np.allclose(dens, outs[obj_src][1]) and np.allclose(traffic, outs[obj_src][2])
    assert not np.allclose(outs["model"][0], outs["oracle"][0])   # the mixes are not trivially equal


def test_model_input_goal_follows_the_models_goal_rule():
    """The agent feeds the goal its model was trained on: the first goal at least goal_lookahead_m away."""
    torch = pytest.importorskip("torch")
    from interfuser_lite.model import PRESETS, InterFuserLite

    rng = np.random.default_rng(0)
    obs = sensor_obs(0, rng)
    obs = Observation(obs.t_s, obs.speed_mps, 0.0, np.zeros(2), np.array([[8.0, 0.0], [8.0, 15.0]]), None,
                      obs.sensors)
    goals = {}
    for lookahead in (0.0, 20.0):
        model = InterFuserLite(PRESETS["lite"].replace(goal_lookahead_m=lookahead))
        batch, _ = InterFuserAgent(perception="model", model=model).model_inputs(obs)
        goals[lookahead] = batch["goal"][0].tolist()
    assert goals[0.0] == pytest.approx([8.0, 0.0]) and goals[20.0] == pytest.approx([8.0, 15.0])
    assert torch.is_tensor(batch["goal"]) and "goal_next" not in batch      # the paper's model reads one goal
    two = InterFuserLite(PRESETS["lite"].replace(goal_points=2))
    batch, _ = InterFuserAgent(perception="model", model=two).model_inputs(obs)
    assert batch["goal"][0].tolist() == pytest.approx([8.0, 0.0])
    assert batch["goal_next"][0].tolist() == pytest.approx([8.0, 15.0])   # the junction's exit: the turn


def test_driving_with_the_pretrained_model_never_imports_the_trainer():
    """Checkpoint loading lives in model/checkpoint.py: the agent and evaluate do not need training/."""
    import os
    import subprocess
    import sys

    code = ("import sys\nimport interfuser_lite.evaluate\nfrom interfuser_lite.driving.agent import InterFuserAgent\n"
            "InterFuserAgent()\nassert 'interfuser_lite.training' not in sys.modules, 'training imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})


def test_a_paper_preset_checkpoint_drives_on_the_papers_cameras():
    """`--preset paper` end to end in the closed loop: the agent takes its input geometry from its
    model (224 px front crop), and the rig evaluate builds for it renders 800x600 cameras."""
    torch = pytest.importorskip("torch")
    from interfuser_lite.evaluate import sensor_rig_for
    from interfuser_lite.model import PRESETS, InterFuserLite
    from interfuser_lite.world.runner import run_route

    torch.manual_seed(0)
    torch.set_num_threads(1)
    agent = InterFuserAgent(perception="model", driving=DrivingConfig(keep_records=True, keep_views=True),
                            model=InterFuserLite(PRESETS["paper"]))
    lite = InterFuserAgent(perception="model", model=InterFuserLite(PRESETS["lite"]))
    assert (agent.preset, lite.preset) == ("paper", "lite")
    rig = sensor_rig_for(agent)
    front = rig.rig.cameras["front"]
    assert (front.width, front.height) == (800, 600)
    lite_front = sensor_rig_for(lite).rig.cameras["front"]
    assert (lite_front.width, lite_front.height) == (400, 300)
    result = run_route("town05", "short-00", agent, seed=0, max_steps=3, sensor_rig=rig)
    assert result is not None and len(agent.records) == 3
    assert agent.views[0]["front"].shape == (3, 224, 224) and agent.views[0]["focus"].shape == (3, 128, 128)
    with pytest.raises(ValueError, match="no preprocessing preset gives this model's input sizes"):
        InterFuserAgent(perception="model", model=InterFuserLite(PRESETS["lite"].replace(front_size=96)))


def scripted_drive(driving: DrivingConfig, outputs: list[tuple[np.ndarray, np.ndarray]], routes: int = 1):
    """Drive 2 control steps per scripted (density, traffic) output (perception at 10 Hz, control at
    20 Hz), `routes` times with a reset in between; returns, per perception step, the density the
    controller planned with and the traffic it acted on."""
    agent = InterFuserAgent(perception="oracle", driving=driving)
    wp = np.column_stack([np.arange(1.0, 11.0), np.zeros(10)])
    script = iter(outputs * routes)
    agent.perceive = lambda obs, model_output=None: (wp, *next(script))
    planned = []
    original = agent.controller.plan_speed
    agent.controller.plan_speed = lambda dens, *a: planned.append(dens.copy()) or original(dens, *a)
    acted = []
    for _ in range(routes):
        agent.reset(None)
        for k in range(2 * len(outputs)):
            agent.run_step(Observation(0.05 * k, 0.0, 0.0, np.zeros(2), np.array([[50.0, 0.0]]), None, None))
            if k % 2 == 0:
                acted.append(agent._traffic.copy())
    return planned, acted


def three_outputs() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(3)
    return [(rng.uniform(0, 1, (20, 20, 7)).astype(np.float32), rng.uniform(0, 1, 3)) for _ in range(3)]


def test_without_momentum_the_controller_decodes_each_perception_step_itself():
    outputs = three_outputs()
    planned, acted = scripted_drive(DrivingConfig(), outputs)
    assert len(planned) == 3
    for (dens, traffic), p, a in zip(outputs, planned, acted):
        assert np.array_equal(p, dens) and p.dtype == dens.dtype and np.array_equal(a, traffic)


@pytest.mark.parametrize("m_dens, m_traffic", [(0.5, 0.0), (0.0, 0.7), (0.3, 0.6)])
def test_momentum_averages_the_outputs_over_the_perception_steps(m_dens, m_traffic):
    outputs = three_outputs()
    planned, acted = scripted_drive(DrivingConfig(density_momentum=m_dens, traffic_momentum=m_traffic), outputs)
    (d0, t0), (d1, t1), (d2, t2) = outputs

    def average(m, x0, x1, x2):   # avg = M avg + (1 - M) new, from the first step
        return [x0, m * x0 + (1 - m) * x1, m * (m * x0 + (1 - m) * x1) + (1 - m) * x2]

    for p, want in zip(planned, average(m_dens, d0, d1, d2)):
        assert np.allclose(p, want, atol=1e-6)
    for a, want in zip(acted, average(m_traffic, t0, t1, t2)):
        assert np.allclose(a, want, atol=1e-12)
    if m_dens > 0:
        assert not np.allclose(planned[2], d2)


def test_the_moving_average_restarts_at_each_route():
    outputs = three_outputs()
    planned, acted = scripted_drive(DrivingConfig(density_momentum=0.5, traffic_momentum=0.5), outputs, routes=2)
    assert len(planned) == 6
    assert np.array_equal(planned[3], outputs[0][0]) and np.array_equal(acted[3], outputs[0][1])   # not the old avg
    assert all(np.allclose(planned[k], planned[k + 3]) and np.allclose(acted[k], acted[k + 3]) for k in range(3))
