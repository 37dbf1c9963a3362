"""ModelConfig: every size and switch of InterFuserLite in one dataclass, and its presets.

`PRESETS["lite"]` is what trains on a CPU here; `PRESETS["paper"]` is the paper's model
(d = 256, K = 6, ResNet-50 cameras + ResNet-18 LiDAR, 224/128 inputs, stride 32; 8 heads, our
choice: the paper gives no head count),
instantiable and counted but not trained here. Ablation switches mirror one row each of
the paper's ablation tables (Section 4.3, Tables 2 and 3).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

# The five sensor inputs, in token order (docs/DESIGN.md section 2).
CAMERA_VIEWS = ("front", "left", "right", "focus")
ALL_SENSORS = CAMERA_VIEWS + ("lidar",)
# The batch entries forward() may read (a data set item has more); goal_next only with goal_points = 2.
INPUT_KEYS = ALL_SENSORS + ("goal", "goal_next")

# Rows of the paper's sensor ablation (Table 2): F front, LR left+right, Fc focus, Li LiDAR.
SENSOR_SUBSETS: dict[str, tuple[str, ...]] = {
    "F": ("front",),
    "F+Li": ("front", "lidar"),
    "F+LR": ("front", "left", "right"),
    "F+LR+Fc": ("front", "left", "right", "focus"),
    "F+LR+Li": ("front", "left", "right", "lidar"),
    "all": ALL_SENSORS,
}

BACKBONES = ("lite", "resnet18", "resnet50")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and switches of InterFuserLite. Frozen: a config is a value (stored in checkpoints)."""

    # --- inputs (docs/DESIGN.md section 2; square images, side length in pixels)
    front_size: int = 112  # front camera crop; 224 in the paper
    side_size: int = 64  # left / right camera crops; 128 in the paper
    focus_size: int = 64  # focus crop of the raw front image; 128 in the paper
    lidar_size: int = 112  # BEV histogram, 28 m / 0.25 m cells; 224 in the paper
    # --- backbones (written in backbone.py)
    camera_backbone: str = "lite"  # shared by the four camera views; "resnet50" in the paper
    lidar_backbone: str = "lite"  # LiDAR BEV; "resnet18" (from scratch) in the paper
    lite_widths: tuple[int, ...] = (32, 64, 96)  # channels of the lite ResNet's stages
    lite_blocks: tuple[int, ...] = (1, 1, 1)  # BasicBlocks per stage: deep enough to see lights
    lite_stem: int = 24  # stem channels; the stem halves the resolution, so stride = 2 * 2^stages
    # --- transformer
    d_model: int = 96  # token width d; small so a batch-32 step fits 1 s on 2 CPU threads
    n_heads: int = 4  # attention heads (d_model / n_heads = 24 per head)
    n_encoder_layers: int = 2  # K in the paper (6); 2 is enough for 151 tokens
    n_decoder_layers: int = 2  # K for the decoder
    ffn_dim: int = 192  # hidden width of each transformer MLP (2048 in the reference)
    dropout: float = 0.0  # residual dropout; 0 in lite: the data set is big relative to the model
    attention_dropout: float = 0.0  # > 0 sends CPU attention down a ~3x slower path
    # --- outputs (docs/DESIGN.md sections 3 and 4)
    n_waypoints: int = 10  # L: waypoints every 2 m of arc length
    density_size: int = 20  # R: the density map is R x R cells of 1 m
    density_channels: int = 7  # [prob, offset x, offset y, heading, half-length, half-width, speed]
    density_hidden: int = 96  # width of the 3-layer density MLP
    gru_hidden: int = 64  # GRU hidden size, h0 = linear embedding of the goal (paper: 64)
    waypoint_spacing_m: float = 2.0  # label spacing along the path; the GRU head starts straight ahead at it
    goal_scale_m: float = 50.0  # goal / this before its embedding (goal points at most 50 m apart): h0 is O(1)
    goal_lookahead_m: float = 0.0  # the goal input skips goals nearer than this (labels.select_goal); 0 = paper
    goal_points: int = 1  # goals the GRU's h0 embeds: the target (1, the paper) or also the one after it (2)
    n_traffic: int = 3  # [light not green, stop sign ahead, in junction]
    # --- ablation switches (paper Tables 2 and 3)
    sensors: tuple[str, ...] = ALL_SENSORS  # which inputs feed the encoder (SENSOR_SUBSETS)
    use_sensor_embedding: bool = True  # "No sensr/pos embd" row turns both of these off
    use_position_encoding: bool = True  # fixed 2D sine position on image tokens
    concat_views: bool = False  # "Concatenated input": left|front|right as one image, one view
    view_mask: bool = False  # "No attn btw views": block-diagonal encoder attention mask

    def __post_init__(self) -> None:
        sensors = tuple(self.sensors)
        object.__setattr__(self, "sensors", sensors)
        object.__setattr__(self, "lite_widths", tuple(self.lite_widths))
        object.__setattr__(self, "lite_blocks", tuple(self.lite_blocks))
        unknown = [s for s in sensors if s not in ALL_SENSORS]
        if unknown or not sensors:
            raise ValueError(
                f"sensors must be a non-empty subset of {ALL_SENSORS}, got {sensors}; "
                f"the paper's rows are SENSOR_SUBSETS = {list(SENSOR_SUBSETS)}"
            )
        if "front" not in sensors:
            raise ValueError(f"every ablation row keeps the front camera; got sensors={sensors}")
        if len(set(sensors)) != len(sensors):
            raise ValueError(f"sensors has duplicates: {sensors}")
        # Keep the canonical token order whatever order the caller gave.
        object.__setattr__(self, "sensors", tuple(s for s in ALL_SENSORS if s in sensors))
        if self.concat_views and not {"left", "right"} <= set(sensors):
            raise ValueError("concat_views needs the left and right cameras in sensors")
        for name in ("camera_backbone", "lidar_backbone"):
            if getattr(self, name) not in BACKBONES:
                raise ValueError(f"{name} must be one of {BACKBONES}, got {getattr(self, name)!r}")
        if self.goal_points not in (1, 2):
            raise ValueError(f"goal_points must be 1 (the paper's target point) or 2 (and the goal after it), "
                             f"got {self.goal_points}")
        if len(self.lite_widths) != len(self.lite_blocks):
            raise ValueError("lite_widths and lite_blocks need one entry per stage")
        if self.d_model % self.n_heads or self.d_model % 4:
            raise ValueError(
                f"d_model ({self.d_model}) must be divisible by n_heads ({self.n_heads}) and by 4 "
                "(the 2D sine encoding uses d/4 frequencies per axis and sin/cos)"
            )

    @property
    def views(self) -> tuple[str, ...]:
        """Token groups in encoder order. With concat_views, left|front|right are one "rgb" view."""
        if not self.concat_views:
            return self.sensors
        rest = tuple(s for s in self.sensors if s not in ("front", "left", "right"))
        return ("rgb",) + rest

    def input_size(self, sensor: str) -> int:
        """Side length [px] the model expects for one sensor's (B, 3, S, S) input."""
        return {
            "front": self.front_size,
            "left": self.side_size,
            "right": self.side_size,
            "focus": self.focus_size,
            "lidar": self.lidar_size,
        }[sensor]

    def to_dict(self) -> dict:
        """Plain dict (lists for tuples) for checkpoints and JSON."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """Inverse of to_dict; unknown keys are an error (a checkpoint from another version)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown ModelConfig fields {sorted(unknown)}; known: {sorted(names)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})

    def replace(self, **changes) -> "ModelConfig":
        """A copy with some fields changed, e.g. `PRESETS["lite"].replace(view_mask=True)`."""
        return replace(self, **changes)


PRESETS: dict[str, ModelConfig] = {
    "lite": ModelConfig(),
    "paper": ModelConfig(
        front_size=224,
        side_size=128,
        focus_size=128,
        lidar_size=224,
        camera_backbone="resnet50",  # ImageNet-pretrained in the paper; random init here
        lidar_backbone="resnet18",
        d_model=256,
        n_heads=8,
        n_encoder_layers=6,
        n_decoder_layers=6,
        ffn_dim=2048,  # the reference's transformer MLP width
        dropout=0.1,  # the reference's transformer dropout
        attention_dropout=0.1,
        density_hidden=256,
    ),
}
