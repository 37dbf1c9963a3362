"""Weather presets as data (docs/DESIGN.md section 1): the renderer and LiDAR read them.

Eight presets after CARLA's. The last two,
`dusk` and `night` are held out for evaluation, as in the paper's protocol.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Weather:
    name: str
    sky_rgb: tuple[int, int, int]      # colour of the sky at the horizon
    light: float                       # global brightness multiplier (1.0 = noon)
    tint_rgb: tuple[float, float, float]  # per-channel colour multiplier of lit surfaces
    fog_density: float                 # [1/m] extinction coefficient; 0 = no fog
    fog_rgb: tuple[int, int, int]      # colour surfaces fade to with depth
    rain: float                        # 0..1: streak density and road wetness (darker, glossier)
    headlights: bool                   # night: actors' headlights and the ego's beams are drawn
    lidar_dropout: float               # extra fraction of LiDAR returns lost (rain, fog)


WEATHERS: dict[str, Weather] = {
    w.name: w
    for w in (
        Weather("clear_noon", (135, 185, 235), 1.00, (1.00, 1.00, 1.00), 0.000, (200, 210, 220), 0.0, False, 0.00),
        Weather("cloudy", (170, 175, 185), 0.80, (0.95, 0.97, 1.00), 0.002, (175, 178, 185), 0.0, False, 0.00),
        Weather("wet", (160, 170, 180), 0.80, (0.92, 0.95, 1.00), 0.003, (170, 175, 180), 0.3, False, 0.02),
        Weather("rain", (120, 125, 135), 0.60, (0.85, 0.90, 1.00), 0.010, (130, 135, 140), 1.0, False, 0.08),
        Weather("fog", (190, 190, 190), 0.75, (0.95, 0.95, 0.95), 0.040, (190, 190, 190), 0.0, False, 0.10),
        Weather("sunset", (240, 150, 90), 0.70, (1.10, 0.85, 0.70), 0.004, (220, 150, 110), 0.0, False, 0.00),
        Weather("dusk", (70, 60, 100), 0.40, (0.80, 0.75, 0.95), 0.006, (70, 65, 90), 0.0, True, 0.00),
        Weather("night", (15, 18, 35), 0.15, (0.70, 0.75, 1.00), 0.004, (20, 22, 35), 0.0, True, 0.00),
    )
}

TRAIN_WEATHERS: tuple[str, ...] = ("clear_noon", "cloudy", "wet", "rain", "fog", "sunset")
TEST_WEATHERS: tuple[str, ...] = ("dusk", "night")
WEATHER_SPLITS: dict[str, tuple[str, ...]] = {"train": TRAIN_WEATHERS, "test": TEST_WEATHERS}


def get_weather(name: str) -> Weather:
    """The preset called `name`; a clear error lists the valid names."""
    try:
        return WEATHERS[name]
    except KeyError:
        raise ValueError(f"unknown weather {name!r}; choose one of {', '.join(WEATHERS)}") from None
