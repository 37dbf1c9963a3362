"""The paper's ablation rows (InterFuser, Tables 2 and 3), the variants that make them, and its claims."""
from __future__ import annotations

from dataclasses import dataclass

# Each row: (DS, RC, IS [%], collisions static, pedestrian, vehicle, red light, agent blocked
# [per km]), mean and std (the paper does not say over how many runs) on CARLA's Town05 Long
# (InterFuser, Tables 2 and 3).
PAPER_COLUMNS = ("DS", "RC", "IS", "collision_static_per_km", "collision_pedestrian_per_km",
                 "collision_vehicle_per_km", "red_light_per_km", "agent_blocked_per_km")


def _paper(*cells: tuple[float, float]) -> dict[str, tuple[float, float]]:
    row = dict(zip(PAPER_COLUMNS, cells))
    row["IS"] = (row["IS"][0] / 100, row["IS"][1] / 100)   # printed in %, kept in [0, 1] as ours
    return row


PAPER: dict[str, dict[str, tuple[float, float]]] = {
    "F": _paper((40.3, 4.3), (99.9, 0.0), (40.3, 5.2), (0.09, 0.01), (0.04, 0.01), (0.11, 0.02), (0.09, 0.02),
                (0, 0)),
    "F+Li": _paper((47.2, 0.9), (96.6, 1.1), (48.9, 2.9), (0.06, 0.01), (0.02, 0.02), (0.09, 0.02), (0.10, 0.02),
                   (0, 0)),
    "F+LR": _paper((43.0, 5.4), (98.0, 2.7), (43.2, 6.2), (0.05, 0.01), (0.01, 0), (0.09, 0.03), (0.12, 0.03),
                   (0, 0)),
    "F+LR+Fc": _paper((46.4, 3.1), (97.1, 5.0), (48.5, 3.3), (0.07, 0.01), (0.01, 0.01), (0.10, 0.02),
                      (0.04, 0.02), (0.02, 0.02)),
    "F+LR+Li": _paper((49.2, 0.7), (89.6, 0.7), (55.3, 2.8), (0.01, 0.01), (0, 0), (0.09, 0.05), (0.10, 0.02),
                      (0.04, 0.02)),
    "F+LR+Fc+Li": _paper((51.6, 3.4), (88.9, 2.5), (58.6, 5.2), (0.01, 0.01), (0, 0), (0.09, 0.05), (0.02, 0.02),
                         (0.07, 0.01)),
    "No sensr/pos embd": _paper((48.6, 4.7), (91.7, 2.4), (52.6, 6.1), (0.05, 0.04), (0.01, 0.01), (0.11, 0.10),
                                (0.05, 0.01), (0.08, 0.1)),
    "Concatenated input": _paper((21.5, 7.6), (97.2, 3.9), (21.5, 8.6), (0.06, 0), (0.03, 0.02), (0.26, 0.05),
                                 (0.20, 0.02), (0, 0.01)),
    "No attn btw views": _paper((46.8, 6.6), (94.1, 3.5), (49.6, 9.8), (0.07, 0.01), (0.01, 0.01), (0.10, 0.02),
                                (0.04, 0.02), (0.01, 0.01)),
    "No safety contrl": _paper((43.9, 4.7), (96.3, 5.2), (45.6, 5.9), (0.05, 0.03), (0.02, 0.01), (0.13, 0.10),
                               (0.10, 0.02), (0.08, 0.2)),
}
PAPER["InterFuser"] = PAPER["F+LR+Fc+Li"]   # Table 3's last row is Table 2's last row


@dataclass(frozen=True)
class Row:
    """One row of the paper's tables: which model variant, driven by which speed rule."""

    name: str                  # the paper's label (PAPER's key)
    table: str                 # "sensors" (Table 2) or "design" (Table 3)
    variant: str               # the trained model (VARIANTS' key): rows may share one
    controller: str = "lp"     # "none" = the "No safety contrl" row


# ModelConfig overrides of each trained variant (model/config.py has the switches).
VARIANTS: dict[str, dict] = {
    "F": {"sensors": ["front"]},
    "F+Li": {"sensors": ["front", "lidar"]},
    "F+LR": {"sensors": ["front", "left", "right"]},
    "F+LR+Fc": {"sensors": ["front", "left", "right", "focus"]},
    "F+LR+Li": {"sensors": ["front", "left", "right", "lidar"]},
    "full": {},
    "no-embedding": {"use_sensor_embedding": False, "use_position_encoding": False},
    "concat": {"concat_views": True},
    "view-mask": {"view_mask": True},
}
ROWS: tuple[Row, ...] = (
    Row("F", "sensors", "F"), Row("F+Li", "sensors", "F+Li"), Row("F+LR", "sensors", "F+LR"),
    Row("F+LR+Fc", "sensors", "F+LR+Fc"), Row("F+LR+Li", "sensors", "F+LR+Li"),
    Row("F+LR+Fc+Li", "sensors", "full"),
    Row("No sensr/pos embd", "design", "no-embedding"), Row("Concatenated input", "design", "concat"),
    Row("No attn btw views", "design", "view-mask"), Row("No safety contrl", "design", "full", "none"),
    Row("InterFuser", "design", "full"),
)
SWEEP_PERCEPTIONS = ("oracle", "model")   # ground truth; the shipped checkpoint (load_checkpoint)

# The paper's claims, as comparisons of our rows: (claim, better row, worse row, column, higher is better).
CLAIMS: tuple[tuple[str, str, str, str, bool], ...] = (
    ("LiDAR adds to the front camera", "F+Li", "F", "DS", True),
    ("the side views add to the front camera", "F+LR", "F", "DS", True),
    ("the focus view cuts red-light infractions", "F+LR+Fc", "F+LR", "red_light_per_km", False),
    ("LiDAR adds to the three cameras", "F+LR+Li", "F+LR", "DS", True),
    ("all four inputs beat F+LR+Li", "F+LR+Fc+Li", "F+LR+Li", "DS", True),
    ("sensor and position embeddings help", "InterFuser", "No sensr/pos embd", "DS", True),
    ("separate view tokens beat one concatenated image", "InterFuser", "Concatenated input", "DS", True),
    ("attention between views helps", "InterFuser", "No attn btw views", "DS", True),
    ("the safety controller adds DS", "InterFuser", "No safety contrl", "DS", True),
)
