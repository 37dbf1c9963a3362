"""InterFuserLite, the paper's model (section 3.2), read in this order:

config.py (sizes, presets, ablation switches) -> backbone.py (ResNets) -> fusion.py
(position encoding, attention, encoder, decoder) -> heads.py (GRU waypoints, density MLP,
traffic) -> interfuser.py (the whole model); checkpoint.py reads a saved one
(`load_checkpoint`, `read_checkpoint`).
"""
from __future__ import annotations

from .checkpoint import CHECKPOINT_FORMAT, PRETRAINED_PATH, load_checkpoint, read_checkpoint
from .config import ALL_SENSORS, CAMERA_VIEWS, INPUT_KEYS, PRESETS, SENSOR_SUBSETS, ModelConfig
from .interfuser import InterFuserLite, count_parameters

PAPER_PARAMETERS = 52_935_567  # the reference implementation's count (InterFuser, CoRL 2022)

__all__ = [
    "ALL_SENSORS",
    "CAMERA_VIEWS",
    "CHECKPOINT_FORMAT",
    "INPUT_KEYS",
    "PAPER_PARAMETERS",
    "PRESETS",
    "PRETRAINED_PATH",
    "SENSOR_SUBSETS",
    "InterFuserLite",
    "ModelConfig",
    "count_parameters",
    "load_checkpoint",
    "read_checkpoint",
]
