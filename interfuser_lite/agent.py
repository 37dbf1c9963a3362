"""InterFuserAgent: perception + the safety controller behind the world's agent seam.

    perception="model"  (observation_kind "sensors"): the SensorRig's raw cameras and LiDAR
        -> preprocess.crop_views / lidar_bev / to_model_input -> InterFuserLite at 10 Hz
        -> waypoints, density map (denormalised to SI), traffic probabilities.
    perception="oracle" (observation_kind "privileged"): the same three outputs from the
        ground truth (`labels.oracle_perception(scene)`, waypoints from the route), also at
        10 Hz, so that the controller can be measured alone.
    perception="model-waypoints" / "model-objects" (observation_kind "privileged+sensors"):
        diagnosis mixes - the model's waypoints with the true objects and traffic, or the
        true waypoints with the model's objects and traffic - to tell route following from
        perception when a learned driver fails (benchmarks/diagnose_driver.py).

Control runs every world step (20 Hz): between perception steps the last outputs are
reused (`control.SafetyController.act`). controller = "lp" (the paper), "reference"
(after the reference implementation's speed rule), "none" (no safety controller); see
control.py. Every step appends a `control.StepRecord` to `self.records` (detections,
forecasts, safe distances, v_d) for the safety mind map (`viz.draw_mind_map`).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from interfuser_lite import labels
from interfuser_lite.control import SPEED_RULES, ControllerConfig, SafetyController, StepRecord
from interfuser_lite.safety_lp import LPParams
from interfuser_lite.world.agent_api import BOTH, PRIVILEGED, SENSORS, Control, Observation
from interfuser_lite.world.geometry import world_to_ego
from interfuser_lite.world.vehicle import DT_S, EGO_LENGTH_M, EGO_WIDTH_M

PERCEPTION_HZ = 10.0   # [Hz] model (or oracle) rate; the world and the controller run at 20 Hz
PERCEPTIONS = ("model", "oracle", "model-waypoints", "model-objects")
_OBSERVATION_KIND = {"model": SENSORS, "oracle": PRIVILEGED, "model-waypoints": BOTH, "model-objects": BOTH}


class InterFuserAgent:
    """The driving agent. See the module docstring.

    checkpoint: a path to a checkpoint, an `InterFuserLite` module, or None for the
        committed pretrained file (`interfuser_lite.load_pretrained()`); unused with
        perception="oracle".
    safety_factor: f of the paper's appendix: s_bar = 2 f, v_max = 6.5 / f.
    keep_records: keep one StepRecord per step (for the mind map); keep_views: also keep
        the model's camera views (uint8, for drawing) in `self.views`, one entry per record,
        the views of every `views_every`-th record only (None elsewhere: memory).
    """

    def __init__(
        self,
        checkpoint: Any = None,
        perception: str = "model",
        controller: str = "lp",
        safety_factor: float = 1.0,
        lp_form: str = "paper",
        lp_solver: str = "closed",
        perception_hz: float = PERCEPTION_HZ,
        config: ControllerConfig | None = None,
        preset: str = "lite",
        keep_records: bool = True,
        keep_views: bool = False,
        views_every: int = 1,
        device: str = "cpu",
    ):
        if perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {perception!r}")
        if controller not in SPEED_RULES:
            raise ValueError(f"controller must be one of {SPEED_RULES} (lp = the paper's LP), got {controller!r}")
        if not perception_hz > 0:
            raise ValueError(f"perception_hz must be > 0, got {perception_hz}")
        self.perception, self.controller_name = perception, controller
        self.observation_kind = _OBSERVATION_KIND[perception]
        self.params = LPParams.from_safety_factor(safety_factor)
        cfg = replace(config or ControllerConfig(), lp_form=lp_form, lp_solver=lp_solver)
        self.controller = SafetyController(controller, self.params, cfg, EGO_LENGTH_M, EGO_WIDTH_M)
        self.period_s = 1.0 / perception_hz
        self.preset, self.device = preset, device
        self.keep_records, self.keep_views = keep_records, keep_views
        self.views_every = max(int(views_every), 1)
        self.model = None
        if perception != "oracle":
            self.model = self._load_model(checkpoint)
        self.reset(None)

    def _load_model(self, checkpoint: Any):
        import torch

        from interfuser_lite.model import InterFuserLite, load_pretrained

        if isinstance(checkpoint, InterFuserLite):
            model = checkpoint
        else:
            model = load_pretrained(None if checkpoint is None else Path(checkpoint), map_location=self.device)
        self._torch = torch
        return model.to(self.device).eval()

    def reset(self, route: Any) -> None:
        self.controller.reset()
        self.records: list[StepRecord] = []
        self.views: list[dict[str, np.ndarray] | None] = []
        self._record: StepRecord | None = None
        self._traffic = np.zeros(3)
        self._last_views: dict[str, np.ndarray] | None = None
        self._next_perception_t: float | None = None
        self._last_t: float | None = None

    # ------------------------------------------------------------------ perception
    def perceive_oracle(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(waypoints (10, 2) ego [m], density (20, 20, 7) SI, traffic probs (3,)) from the scene."""
        if obs.scene is None:
            raise ValueError("the oracle agent needs a privileged observation (obs.scene); "
                             "run it with observation_kind 'privileged'")
        scene = obs.scene
        wp = labels.waypoints_ego(scene.route_path, scene.ego.xy, scene.ego.yaw_rad)
        p = labels.oracle_perception(scene)
        return wp.astype(np.float64), p["density_map"], p["traffic"].astype(np.float64)

    def model_inputs(self, obs: Observation) -> tuple[dict, dict[str, np.ndarray]]:
        """The model's batch (B = 1) from a sensor observation, and the uint8 views."""
        from interfuser_lite.preprocess import crop_views, lidar_bev, to_model_input

        torch = self._torch
        if obs.sensors is None:
            raise ValueError("the model agent needs sensor observations (obs.sensors); pass a SensorRig "
                             "to runner.run_route(..., sensor_rig=SensorRig(seed))")
        views = crop_views(obs.sensors, self.preset)
        x = to_model_input(views)
        batch = {k: torch.from_numpy(v)[None].to(self.device) for k, v in x.items()}
        batch["lidar"] = torch.from_numpy(lidar_bev(obs.sensors["lidar"], self.preset))[None].to(self.device)
        goals = labels.select_goals(obs.goal_points_world, obs.gps_xy, self.model.cfg.goal_lookahead_m, 2)
        goals = world_to_ego(goals, obs.gps_xy, obs.compass_rad) if goals is not None else np.zeros((2, 2))
        batch["goal"] = torch.tensor(goals[0], dtype=torch.float32)[None].to(self.device)
        if self.model.cfg.goal_points == 2:
            batch["goal_next"] = torch.tensor(goals[1], dtype=torch.float32)[None].to(self.device)
        return batch, views

    def perceive_model(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(waypoints (10, 2) ego [m], density (20, 20, 7) SI, traffic probs (3,)) from the model."""
        torch = self._torch
        batch, views = self.model_inputs(obs)
        self._last_views = views
        with torch.no_grad():
            out = self.model(batch)
        wp = out["waypoints"][0].double().cpu().numpy()
        dens = labels.denormalize_density(out["density"][0].float().cpu().numpy())
        traffic = torch.sigmoid(out["traffic"][0]).double().cpu().numpy()
        return wp, dens, traffic

    def perceive(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(waypoints, density SI, traffic probs) by self.perception (see the module docstring)."""
        if self.perception == "model":
            return self.perceive_model(obs)
        if self.perception == "oracle":
            return self.perceive_oracle(obs)
        model_out, true_out = self.perceive_model(obs), self.perceive_oracle(obs)
        if self.perception == "model-waypoints":
            return model_out[0], true_out[1], true_out[2]
        return true_out[0], model_out[1], model_out[2]           # model-objects

    # ------------------------------------------------------------------ the seam
    def wants_sensors(self, t_s: float) -> bool:
        """True when run_step at time t_s will run perception (so a caller can skip rendering)."""
        return self._record is None or t_s >= self._next_perception_t - 1e-9

    def run_step(self, obs: Observation) -> Control:
        t = float(obs.t_s)
        dt = DT_S if self._last_t is None else max(t - self._last_t, 1e-6)
        self._last_t = t
        if self.perception != "model" and obs.scene is not None:
            ego_xy, ego_yaw = obs.scene.ego.xy, obs.scene.ego.yaw_rad
        else:
            ego_xy, ego_yaw = np.asarray(obs.gps_xy, dtype=np.float64), float(obs.compass_rad)
        speed = float(obs.speed_mps)
        if self.wants_sensors(t):
            wp, dens, traffic = self.perceive(obs)
            self._record = self.controller.plan_speed(dens, wp, ego_xy, ego_yaw, speed, t)
            self._traffic = traffic
            self._next_perception_t = t + self.period_s if self._next_perception_t is None \
                else max(self._next_perception_t + self.period_s, t + 0.5 * self.period_s)
        rec = self._record
        c = self.controller.act(rec, self._traffic, speed, dt)
        if self.keep_records:
            self.records.append(replace(rec, t_s=t, speed_mps=speed, control=c,
                                        traffic=np.asarray(self._traffic, dtype=np.float64).copy()))
            if self.keep_views:
                keep = (len(self.records) - 1) % self.views_every == 0
                self.views.append(self._last_views if keep else None)
        return Control(c.steer, c.throttle, c.brake)
