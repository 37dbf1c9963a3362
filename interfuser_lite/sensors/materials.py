"""Materials of the rendered world: base colours, LiDAR reflectivities, the sun's shading.

Shared by `mesh.py` (items), `static_mesh.py` (the town's ground and buildings) and the
cameras (`camera.py`: the ground colours) and the LiDAR (`lidar.py`: reflectivities).
"""
from __future__ import annotations

import numpy as np

from interfuser_lite.world.scene import GREEN, RED, YELLOW

SUN_DIR_WORLD = np.array([0.45, 0.3, 0.84]) / np.linalg.norm([0.45, 0.3, 0.84])  # towards the sun

# Colours (RGB, 0-255, before light and fog).
ROAD_RGB = (78, 78, 84)
SIDEWALK_RGB = (165, 160, 152)
CROSSWALK_RGB = (232, 232, 228)
MARKING_RGB = (238, 238, 230)
GRASS_RGB = (92, 122, 70)
POLE_RGB = (70, 72, 76)
HOUSING_RGB = (35, 35, 38)
GLASS_RGB = (55, 68, 85)
LEGS_RGB = (45, 52, 80)
SKIN_RGBS = ((236, 198, 164), (200, 150, 110), (141, 98, 66), (95, 65, 45))
SIGN_RED_RGB = (200, 20, 24)
SIGN_BACK_RGB = (150, 150, 150)
SIGN_BAR_RGB = (245, 245, 245)
LAMP_LIT_RGB = {RED: (255, 45, 30), YELLOW: (255, 205, 0), GREEN: (40, 255, 110)}
LAMP_DARK_RGB = {RED: (70, 22, 18), YELLOW: (70, 58, 12), GREEN: (15, 62, 30)}
WINDOW_NIGHT_RGB = (110, 92, 52)   # lit windows at night (drawn unlit by the ambient light)
HEADLIGHT_RGB = (255, 250, 215)
TAILLIGHT_RGB = (230, 25, 20)

# LiDAR reflectivities (the intensity channel), by material.
REFLECT_GROUND = 0.25
REFLECT_BUILDING = 0.45
REFLECT_VEHICLE = 0.85
REFLECT_SOFT = 0.45           # pedestrians, cyclists
REFLECT_POLE = 0.65


def shade(normals_world: np.ndarray) -> np.ndarray:
    """Lambert-ish shading from a fixed sun, so the faces of a box read as 3D."""
    return np.clip(0.62 + 0.38 * (normals_world @ SUN_DIR_WORLD), 0.45, 1.0)
