"""What a minitown data set is asked to be: `GenerateConfig` (every option that decides its bytes),
the defaults it records (the format, the save rate, the chunk size, the compression), its checks,
the committed sample's config, and the command that makes, repairs or finishes a data set (what
every error about a data set tells the user to run). Generation is `generation.py`, the shard
format `format.py`."""
from __future__ import annotations

import math
import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path

from interfuser_lite.bev import SPLIT_HEIGHT_M
from interfuser_lite.world.weather import WEATHER_SPLITS, WEATHERS

FORMAT = "interfuser_lite.minitown"
FORMAT_VERSION = 1
SAVE_EVERY_STEPS = 10           # 20 Hz simulation -> frames at 2 Hz (docs/DESIGN.md section 3)
MAX_CHUNK_FRAMES = 200          # [frames] per route run (100 s of driving): many short
                                # drives give more towns/weathers/events per 1000 frames
COMPRESS_LEVEL = 0              # 0: members stored uncompressed, so the Dataset memory-maps
                                # frames (random access costs no decompression; ~115 KB a
                                # frame on disk); 1-9: deflate at that zlib level (the sample)


@dataclass
class GenerateConfig:
    """Everything that decides the bytes of a data set (the worker count does not)."""

    towns: list[str]                    # town names, e.g. ["town01", "town02"]
    weathers: list[str]                 # weather preset names
    frames: int                         # frames to save in total
    seed: int = 0                       # base seed; chunk k uses SeedSequence([seed, k])
    raw: bool = False                   # also keep raw 400x300 images and point clouds
    raw_points_dtype: str = "float32"   # float16 halves raw point clouds (the sample)
    raw_every: int = 1                  # keep raw sensors of every k-th frame of a route run
    route_kinds: list[str] = field(default_factory=lambda: ["short", "long"])  # world.routes sets
    preset: str = "lite"                # preprocess preset: crop sizes and BEV cells
    save_every_steps: int = SAVE_EVERY_STEPS
    max_chunk_frames: int = MAX_CHUNK_FRAMES
    split_height_m: float = SPLIT_HEIGHT_M  # LiDAR BEV split height [m]
    recovery_noise_hz: float = 0.0      # steering perturbations per second (world.expert.NoisyExpert); 0 = clean expert
    recovery_noise_mode: str = "offset"  # "offset" or "lapse" (world.expert.NOISE_MODES)
    goal_lookahead_m: float = 0.0       # the goal label skips goals nearer than this (labels.select_goal); 0 = paper
    compress_level: int = COMPRESS_LEVEL
    code: str = ""                      # fingerprint of the generating code (set by generate)
    format: str = FORMAT
    version: int = FORMAT_VERSION


def check_config(cfg: GenerateConfig) -> None:
    """Raise ValueError naming the option when `cfg` cannot make a data set; called before any
    folder is touched, so a bad option (a NaN included: the manifest must stay plain JSON) costs nothing."""
    from interfuser_lite.preprocess import PRESETS
    from interfuser_lite.world.expert import NOISE_MODES
    from interfuser_lite.world.towns import TOWNS

    if not cfg.towns:
        raise ValueError(f"--towns names no town; choose from {', '.join(TOWNS)}")
    for t in cfg.towns:
        if t not in TOWNS:
            raise ValueError(f"unknown town {t!r}; choose from {', '.join(TOWNS)}")
    if not cfg.weathers:
        raise ValueError("--weathers names no weather; choose train, test, all or a comma list of presets")
    for w in cfg.weathers:
        if w not in WEATHERS:
            raise ValueError(f"unknown weather {w!r}; choose from {', '.join(WEATHERS)} or train/test/all")
    if cfg.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {cfg.frames}")
    for option, value in (("--recovery-noise-hz", cfg.recovery_noise_hz), ("--goal-lookahead-m", cfg.goal_lookahead_m)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{option} must be a finite number >= 0 (0: as in the paper), got {value}")
    if not math.isfinite(cfg.split_height_m):
        raise ValueError(f"split_height_m must be a finite number [m], got {cfg.split_height_m}")
    if cfg.recovery_noise_mode not in NOISE_MODES:
        raise ValueError(f"--recovery-noise-mode must be one of {', '.join(NOISE_MODES)}, "
                         f"got {cfg.recovery_noise_mode!r}")
    if cfg.preset not in PRESETS:
        raise ValueError(f"--preset must be one of {', '.join(PRESETS)}, got {cfg.preset!r}")
    for name in ("raw_every", "max_chunk_frames", "save_every_steps"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(cfg, name)}")


SAMPLE_FRAMES = 100
SAMPLE_CHUNK_FRAMES = 25        # 4 routes of 12.5 s: four towns, four weathers
SAMPLE_RAW_EVERY = 4            # raw sensors of 25 frames (~190 KB each, mostly the point cloud): 7 MB in all


def sample_config() -> GenerateConfig:
    """The committed sample: 100 frames over the four train towns, raw sensors kept."""
    from interfuser_lite.world.towns import TRAIN_TOWNS

    return GenerateConfig(towns=list(TRAIN_TOWNS), weathers=list(WEATHER_SPLITS["train"]),
                          frames=SAMPLE_FRAMES, seed=0, raw=True, raw_points_dtype="float16",
                          raw_every=SAMPLE_RAW_EVERY,
                          max_chunk_frames=SAMPLE_CHUNK_FRAMES, compress_level=9)


CLI_OPTIONS = {"towns": "--towns", "weathers": "--weathers", "frames": "--frames", "seed": "--seed",
               "raw": "--raw", "preset": "--preset", "recovery_noise_hz": "--recovery-noise-hz",
               "recovery_noise_mode": "--recovery-noise-mode", "goal_lookahead_m": "--goal-lookahead-m"}
_NOT_OPTIONS = ("code", "format", "version")   # recorded by generate itself


def is_sample_config(config: dict) -> bool:
    """True when `config` is the committed sample's (`sample_config`), made by this or an older
    version of the code: every option it records that the sample config still has is the sample's,
    the code fingerprint and format version aside (an older code may have recorded fewer options)."""
    want = asdict(sample_config())
    shared = [k for k in config if k in want and k not in _NOT_OPTIONS]
    return {"towns", "weathers", "frames", "seed", "raw"} <= set(shared) and all(config[k] == want[k] for k in shared)


def repair_command(root: str | Path, config: dict | None, resume: bool = True) -> str:
    """The command that makes data set `root` as `config` (a manifest's) describes it, every option
    spelled out, so that following it repairs or finishes that very set: `sample` for the committed
    sample, `generate ... --resume` otherwise, or a Python call when the set used options the command
    line does not offer. config None (the manifest is lost): `generate ... --out root`."""
    root = Path(root)
    out = shlex.quote(str(root))
    if config is None:
        if root.name == "sample":
            return f"python -m interfuser_lite sample --out {out}"
        return f"python -m interfuser_lite generate ... --out {out}" + (" --resume" if resume else "")
    if is_sample_config(config):
        return f"python -m interfuser_lite sample --out {out}"
    defaults = asdict(GenerateConfig(towns=[], weathers=[], frames=1))
    fields = {k: v for k, v in config.items() if k not in _NOT_OPTIONS}
    if any(v != defaults.get(k) for k, v in fields.items() if k not in CLI_OPTIONS):
        return (f'python -c "from interfuser_lite.data import GenerateConfig, generate; '
                f'generate(GenerateConfig(**{fields!r}), {str(root)!r}, resume={resume})"')
    parts = ["python -m interfuser_lite generate"]
    for key, flag in CLI_OPTIONS.items():
        value = fields.get(key, defaults[key])
        if key == "raw":
            parts += [flag] if value else []
        else:
            parts.append(f"{flag} {shlex.quote(','.join(value) if isinstance(value, list) else str(value))}")
    parts.append(f"--out {out}")
    return " ".join(parts + (["--resume"] if resume else []))


def fix_hint(root: Path, config: dict | None = None) -> str:
    """How to repair or finish data set `root`: the command that made it (every option), with --resume."""
    return f"repair it (shards that verify are kept) with: {repair_command(root, config)}"


def rebuild_hint(root: Path) -> str:
    """How to rebuild data set `root` when its manifest is unreadable or of another format."""
    return ("rebuild it, keeping the shards that verify, by running the command that made the data set again "
            f"with --resume (e.g. `make data`, or {repair_command(root, None)})")
