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
reused (`safety_controller.SafetyController.act`). How it drives - the checkpoint, the speed rule
(`controller`: "lp" the paper's, "reference", "none"; safety_controller.py), the safety factor, the
LP's form and solver, the deadlock timeouts, the curve limit, the records - is one
`driving.config.DrivingConfig`. With `keep_records` every step appends a
`safety_controller.StepRecord` to `self.records` (detections, forecasts, safe distances, v_d) for the
safety mind map (`viz.draw_mind_map`).

Temporal filters (not in the paper; off by default): with `density_momentum` M > 0 the controller
decodes avg = M avg + (1 - M) new of the density maps, and with `traffic_momentum` the same of the
three traffic probabilities, as the reference agent keeps a moving average of its traffic outputs.
The average starts from the route's first perception step (not from zeros) and restarts at every
`reset`. The density map is ego-frame (20 x 20 cells of 1 m, x in [-2, 18] m) and all seven channels
are averaged cell by cell, as the reference agent does, without compensating the ego's motion between
perception steps (about 0.6 m at 6 m/s and 10 Hz) and without wrapping the heading: an object in the
average lags and smears along the motion, so M stays small (the map forgets to a tenth in
log(0.1) / log(M) steps: 3.3 at M = 0.5).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from interfuser_lite import labels
from interfuser_lite.driving.config import DrivingConfig
from interfuser_lite.driving.safety_controller import SafetyController, StepRecord
from interfuser_lite.world.agent_api import BOTH, PRIVILEGED, SENSORS, Control, Observation
from interfuser_lite.world.geometry import world_to_ego
from interfuser_lite.world.vehicle import DT_S, EGO_LENGTH_M, EGO_WIDTH_M

PERCEPTION_HZ = 10.0   # [Hz] model (or oracle) rate; the world and the controller run at 20 Hz
PERCEPTIONS = ("model", "oracle", "model-waypoints", "model-objects")
_OBSERVATION_KIND = {"model": SENSORS, "oracle": PRIVILEGED, "model-waypoints": BOTH, "model-objects": BOTH}


def input_preset(cfg: Any) -> str:
    """The preprocessing preset (`preprocess.PRESETS`) whose crops and BEV grid are a model's input
    sizes: a `--preset paper` checkpoint drives on 800x600 cameras, a lite one on 400x300."""
    from interfuser_lite.preprocess import PRESETS

    for name, p in PRESETS.items():
        if (p.front_crop, p.side_crop, p.focus_crop, p.bev_grid.height) == \
                (cfg.front_size, cfg.side_size, cfg.focus_size, cfg.lidar_size):
            return name
    raise ValueError(f"no preprocessing preset gives this model's input sizes (front {cfg.front_size}, side "
                     f"{cfg.side_size}, focus {cfg.focus_size}, LiDAR {cfg.lidar_size} px); the presets are "
                     f"{', '.join(PRESETS)}: train the checkpoint with one of them (train --preset)")


class InterFuserAgent:
    """The driving agent. See the module docstring.

    perception: "model", "oracle", "model-waypoints" or "model-objects" (module docstring).
    driving: how it drives (`DrivingConfig`; its checkpoint is the model's, unless `model` is given).
    model: an `InterFuserLite` module to drive with instead of a checkpoint file (lessons, tests);
        with neither, the committed pretrained file (`interfuser_lite.model.load_checkpoint()`). The
        oracle reads no model.
    """

    def __init__(self, perception: str = "model", driving: DrivingConfig = DrivingConfig(), model: Any = None):
        if perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {perception!r}")
        if model is not None and driving.checkpoint is not None:
            raise ValueError(f"give the model or a checkpoint ({driving.checkpoint!r}), not both")
        self.perception, self.driving = perception, driving
        self.observation_kind = _OBSERVATION_KIND[perception]
        self.params = driving.lp_params()
        self.controller = SafetyController(driving.controller, self.params, driving.controller_config(),
                                           EGO_LENGTH_M, EGO_WIDTH_M)
        self.period_s = 1.0 / PERCEPTION_HZ
        self.model = None
        self.preset = "lite"   # the inputs' geometry (preprocess.PRESETS): the checkpoint's, below
        if perception != "oracle":
            self.model = self._load_model(driving.checkpoint if model is None else model)
            self.preset = input_preset(self.model.cfg)
        self.reset(None)

    def _load_model(self, checkpoint: Any):
        import torch

        from interfuser_lite.model import InterFuserLite, load_checkpoint

        device = self.driving.device
        if isinstance(checkpoint, InterFuserLite):
            model = checkpoint
        else:
            model = load_checkpoint(None if checkpoint is None else Path(checkpoint), map_location=device)
        self._torch = torch
        return model.to(device).eval()

    def reset(self, route: Any) -> None:
        self.controller.reset()
        self.records: list[StepRecord] = []
        self.views: list[dict[str, np.ndarray] | None] = []
        self._record: StepRecord | None = None
        self._traffic = np.zeros(3)
        self._density_avg: np.ndarray | None = None    # the moving averages (None: no step yet)
        self._traffic_avg: np.ndarray | None = None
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

        torch, preset, device = self._torch, self.preset, self.driving.device
        if obs.sensors is None:
            raise ValueError("the model agent needs sensor observations (obs.sensors); pass a SensorRig "
                             "to runner.run_route(..., sensor_rig=SensorRig(seed))")
        views = crop_views(obs.sensors, preset)
        x = to_model_input(views)
        batch = {k: torch.from_numpy(v)[None].to(device) for k, v in x.items()}
        batch["lidar"] = torch.from_numpy(lidar_bev(obs.sensors["lidar"], preset))[None].to(device)
        goals = labels.select_goals(obs.goal_points_world, obs.gps_xy, self.model.cfg.goal_lookahead_m, 2)
        goals = world_to_ego(goals, obs.gps_xy, obs.compass_rad) if goals is not None else np.zeros((2, 2))
        batch["goal"] = torch.tensor(goals[0], dtype=torch.float32)[None].to(device)
        if self.model.cfg.goal_points == 2:
            batch["goal_next"] = torch.tensor(goals[1], dtype=torch.float32)[None].to(device)
        return batch, views

    def perceive_model(self, obs: Observation, model_output: tuple[dict, dict] | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(waypoints (10, 2) ego [m], density (20, 20, 7) SI, traffic probs (3,)) from the model.

        model_output: (the model's outputs for this observation, batch 1; its views), computed by a
        caller that ran several agents' inputs in one batch (lockstep.py); None: run the model here."""
        torch = self._torch
        if model_output is None:
            batch, views = self.model_inputs(obs)
            with torch.inference_mode():   # no autograd bookkeeping at all: the same numbers as no_grad, faster
                out = self.model(batch)
        else:
            out, views = model_output
        self._last_views = views
        wp = out["waypoints"][0].double().cpu().numpy()
        dens = labels.denormalize_density(out["density"][0].float().cpu().numpy())
        traffic = torch.sigmoid(out["traffic"][0]).double().cpu().numpy()
        return wp, dens, traffic

    def perceive(self, obs: Observation, model_output: tuple[dict, dict] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(waypoints, density SI, traffic probs) by self.perception (see the module docstring);
        model_output as in `perceive_model`."""
        if self.perception == "model":
            return self.perceive_model(obs, model_output)
        if self.perception == "oracle":
            return self.perceive_oracle(obs)
        model_out, true_out = self.perceive_model(obs, model_output), self.perceive_oracle(obs)
        if self.perception == "model-waypoints":
            return model_out[0], true_out[1], true_out[2]
        return true_out[0], model_out[1], model_out[2]           # model-objects

    def filter_outputs(self, density: np.ndarray, traffic: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (density (20, 20, 7) SI, traffic (3,)) the controller decodes: each output itself where
        its momentum is 0 (the paper's), else its moving average avg = M avg + (1 - M) new since the
        route's first perception step (module docstring: ego-frame, no motion compensation)."""
        m = self.driving.density_momentum
        if m > 0:
            self._density_avg = density if self._density_avg is None else m * self._density_avg + (1 - m) * density
            density = self._density_avg
        m = self.driving.traffic_momentum
        if m > 0:
            self._traffic_avg = traffic if self._traffic_avg is None else m * self._traffic_avg + (1 - m) * traffic
            traffic = self._traffic_avg
        return density, traffic

    # ------------------------------------------------------------------ the seam
    def wants_sensors(self, t_s: float) -> bool:
        """True when run_step at time t_s will run perception (so a caller can skip rendering)."""
        return self._record is None or t_s >= self._next_perception_t - 1e-9

    def run_step(self, obs: Observation, model_output: tuple[dict, dict] | None = None) -> Control:
        """One 20 Hz step; perception at 10 Hz (`wants_sensors`). model_output: see `perceive_model`
        (given only at a perception step)."""
        t = float(obs.t_s)
        dt = DT_S if self._last_t is None else max(t - self._last_t, 1e-6)
        self._last_t = t
        if self.perception != "model" and obs.scene is not None:
            ego_xy, ego_yaw = obs.scene.ego.xy, obs.scene.ego.yaw_rad
        else:
            ego_xy, ego_yaw = np.asarray(obs.gps_xy, dtype=np.float64), float(obs.compass_rad)
        speed = float(obs.speed_mps)
        if model_output is not None and not self.wants_sensors(t):
            raise ValueError(f"a model output was given at t = {t:.2f} s, between perception steps (wants_sensors)")
        if self.wants_sensors(t):
            wp, dens, traffic = self.perceive(obs, model_output)
            dens, traffic = self.filter_outputs(dens, traffic)
            self._record = self.controller.plan_speed(dens, wp, ego_xy, ego_yaw, speed, t)
            self._traffic = traffic
            self._next_perception_t = t + self.period_s if self._next_perception_t is None \
                else max(self._next_perception_t + self.period_s, t + 0.5 * self.period_s)
        rec = self._record
        c = self.controller.act(rec, self._traffic, speed, dt)
        if self.driving.keep_records:
            self.records.append(replace(rec, t_s=t, speed_mps=speed, control=c,
                                        traffic=np.asarray(self._traffic, dtype=np.float64).copy()))
            if self.driving.keep_views:
                keep = (len(self.records) - 1) % self.driving.views_every == 0
                self.views.append(self._last_views if keep else None)
        return c
