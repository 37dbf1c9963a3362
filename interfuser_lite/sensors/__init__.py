"""The sensor rig: three cameras and a LiDAR on the ego vehicle (docs/DESIGN.md section 2).

    rig = SensorRig(seed=0)
    raw = rig(scene)   # {"rgb_front", "rgb_left", "rgb_right": (300, 400, 3) uint8 RGB,
                       #  "lidar": (N, 4) float32 ego frame x, y, z [m], intensity [0, 1]}

The world never imports this package; the runner receives a rig as a callable. One
`build_mesh` per frame is shared by the cameras and the LiDAR. The rig's random
generator (seeded at construction) drives the LiDAR noise and the rain streaks, so
the same seed and the same scenes give the same bytes.
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.sensors.camera import RIG, Camera, face_colours, make_rig, render
from interfuser_lite.sensors.lidar import sweep
from interfuser_lite.sensors.mesh import build_mesh
from interfuser_lite.world.scene import Scene
from interfuser_lite.world.weather import get_weather

CAMERA_KEYS = {"front": "rgb_front", "left": "rgb_left", "right": "rgb_right"}

__all__ = ["SensorRig", "Camera", "RIG", "make_rig", "render", "sweep", "build_mesh", "CAMERA_KEYS"]


class SensorRig:
    """Callable `rig(scene) -> dict` of raw sensor data (see the module docstring).

    seed: seeds the generator for LiDAR noise/dropout and rain streaks.
    width, height: camera resolution (400x300 lite; 800x600 for the paper preset).
    lidar: set False to skip the sweep (camera-only uses).
    """

    def __init__(self, seed: int = 0, width: int = 400, height: int = 300, lidar: bool = True) -> None:
        self.cameras = make_rig(width, height)
        self.rng = np.random.default_rng(seed)
        self.lidar = lidar

    def __call__(self, scene: Scene) -> dict[str, np.ndarray]:
        if not isinstance(scene, Scene):
            raise ValueError(f"SensorRig expects an interfuser_lite.world.scene.Scene, got {type(scene).__name__}")
        weather = get_weather(scene.weather)
        mesh = build_mesh(scene, weather)
        front = self.cameras["front"]
        colours = face_colours(mesh, weather, np.array([front.x_m, front.y_m, front.z_m]))  # shared optical centre
        out = {key: render(scene, self.cameras[name], mesh=mesh, rng=self.rng, colours=colours)
               for name, key in CAMERA_KEYS.items()}
        if self.lidar:
            out["lidar"] = sweep(scene, self.rng, mesh=mesh)
        return out
