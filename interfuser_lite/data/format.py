"""The minitown shard format and manifest: writing, reading and checking them (docs/DESIGN.md section 3).

Shard format (a `.npz`: a zip of `.npy` members, written with a fixed zip date so the
same seed gives the same bytes). N frames, per-frame arrays with a leading N:

    front (N, 3, 112, 112) uint8      left, right, focus (N, 3, 64, 64) uint8
    lidar_counts (N, 2, 112, 112) uint8  LiDAR points per BEV cell [below, above the
                                      split height], saturated at 255; the model's
                                      3-channel histogram is `bev.counts_to_histogram`
    waypoints (N, 10, 2) float32 [m]  goal, goal_next (N, 2) float32 [m]  speed (N,) float32 [m/s]
    density_map (N, 20, 20, 7) float32 SI units     traffic (N, 3) float32 {0, 1}
    ego_pose (N, 3) float64 [x m, y m, yaw rad] world   t_s (N,) float64 [s]
    actors (A,) structured ACTOR_DTYPE: every actor of every frame (`frame` says which)
    town, route, weather: () str     chunk, seed: () int64
    config: () str, the generation config (JSON, `shard_config`): every option that decides
                                      the bytes, so a shard proves which data set it belongs to
                                      when the manifest is lost (generation.recover_shards)
  with --raw also, for the R frames listed in raw_frame (R,) int32 (every frame, or every
  `raw_every`-th: the committed sample keeps one in four to stay under 10 MB):
    rgb_front, rgb_left, rgb_right (R, 300, 400, 3) uint8
    lidar_points (P, 4) float32 (float16 in the sample) ego frame [m]; raw frame r is rows
    lidar_offsets[r]:lidar_offsets[r+1] of lidar_offsets (R + 1,) int64

`manifest.json` records the generation config, the per-frame fields' shapes and dtypes,
every shard with its sha256 and frame count, and `complete` (false until `generate` has
written the last shard: the readers refuse a half-made set). It holds plain JSON only
(no NaN or infinity: the options are checked before generation starts).
"""
from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

from interfuser_lite import atomic, labels
from interfuser_lite.atomic import atomic_path
from interfuser_lite.data.config import (
    COMPRESS_LEVEL,
    FORMAT,
    FORMAT_VERSION,
    fix_hint,
    rebuild_hint,
    repair_command,
)
from interfuser_lite.world.geometry import world_to_ego, wrap_angle
from interfuser_lite.world.scene import ACTOR_KINDS, Scene

COUNT_SATURATION = 255          # LiDAR counts per cell stored as uint8
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed member timestamp: same arrays -> same shard bytes
MANIFEST = "manifest.json"
SHARD_PATTERN = "shard-{:05d}.npz"

ACTOR_DTYPE = np.dtype([
    ("frame", "<i4"), ("actor_id", "<i4"),
    ("kind", "u1"),               # index into world.scene.ACTOR_KINDS
    ("parked", "?"),
    ("x", "<f4"), ("y", "<f4"), ("yaw", "<f4"),              # world frame [m, rad]
    ("x_ego", "<f4"), ("y_ego", "<f4"), ("yaw_ego", "<f4"),  # ego frame [m, rad]
    ("speed", "<f4"), ("length", "<f4"), ("width", "<f4"), ("height", "<f4"),  # [m/s, m]
])
SHARD_SCALARS = ("town", "route", "weather", "chunk", "seed", "config")
RAW_IMAGE_KEYS = ("rgb_front", "rgb_left", "rgb_right")


def frame_fields(preset: str = "lite") -> dict[str, tuple[tuple[int, ...], str]]:
    """Per-frame arrays of a shard: {name: (shape without the leading N, dtype)}."""
    from interfuser_lite.preprocess import get_preset

    p = get_preset(preset)
    sf, ss, sc = p.front_crop, p.side_crop, p.focus_crop
    H, W = p.bev_grid.shape
    R, C = labels.GRID_SIZE, labels.DENSITY_CHANNELS
    fields = {
        "front": ((3, sf, sf), "uint8"), "left": ((3, ss, ss), "uint8"),
        "right": ((3, ss, ss), "uint8"), "focus": ((3, sc, sc), "uint8"),
        "lidar_counts": ((2, H, W), "uint8"),
        "waypoints": ((labels.NUM_WAYPOINTS, 2), "float32"), "goal": ((2,), "float32"),
        "goal_next": ((2,), "float32"),
        "speed": ((), "float32"), "density_map": ((R, R, C), "float32"),
        "traffic": ((len(labels.TRAFFIC_NAMES),), "float32"),
        "ego_pose": ((3,), "float64"), "t_s": ((), "float64"),
    }
    return fields


def raw_fields(preset: str = "lite") -> dict[str, tuple[tuple[int, ...], str]]:
    """Raw camera images of a --raw shard: {name: (shape without the leading R, dtype)}."""
    from interfuser_lite.preprocess import get_preset

    ch, cw = get_preset(preset).camera_hw
    return {key: ((ch, cw, 3), "uint8") for key in RAW_IMAGE_KEYS}


# ----------------------------------------------------------------------------- shard files
def shard_config(config: dict) -> str:
    """The `config` member of every shard: the manifest's config as sorted JSON, without the
    code fingerprint (it changes with every edit of the simulator or labels, and the committed
    sample's shards should not; the manifest keeps it)."""
    return json.dumps({k: v for k, v in config.items() if k != "code"}, sort_keys=True, allow_nan=False)


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_shard(path: str | Path, arrays: dict[str, np.ndarray], compress_level: int = COMPRESS_LEVEL) -> str:
    """Write `arrays` as an .npz at `path` atomically and deterministically; returns its sha256.

    np.savez stamps each member with the current time, so two identical data sets would
    differ in bytes; here every member gets ZIP_DATE and members go in sorted order.
    """
    path = Path(path)
    method = zipfile.ZIP_DEFLATED if compress_level > 0 else zipfile.ZIP_STORED
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", compression=method, allowZip64=True) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(name + ".npy", date_time=ZIP_DATE)
            info.compress_type = method
            if compress_level > 0:
                # The member's zlib level: `_compresslevel` up to Python 3.12, `compress_level` after.
                setattr(info, "compress_level" if hasattr(info, "compress_level") else "_compresslevel", compress_level)
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asarray(arrays[name]), allow_pickle=False)
    return sha256_file(path)


def read_shard(path: str | Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """Arrays of a shard (all, or only `keys`), decompressed into memory."""
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in (keys if keys is not None else npz.files)}


def open_shard(path: str | Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Arrays `keys` of a shard without reading them: stored (uncompressed) members become
    read-only views on one memory map of the file; deflated members are decompressed.

    A stored .npy member is its local zip header, then the .npy header, then the raw array,
    so the array starts at a fixed byte offset of the shard file.
    """
    import mmap
    import struct

    out: dict[str, np.ndarray] = {}
    with open(path, "rb") as f, zipfile.ZipFile(f) as zf:
        infos = {i.filename[:-4]: i for i in zf.infolist() if i.filename.endswith(".npy")}
        missing = [k for k in keys if k not in infos]
        if missing:
            raise KeyError(f"no array(s) {missing} in {path}")
        mm = None
        for k in keys:
            info = infos[k]
            if info.compress_type != zipfile.ZIP_STORED:
                with zf.open(info) as member:
                    out[k] = np.lib.format.read_array(member, allow_pickle=False)
                continue
            f.seek(info.header_offset)
            local = f.read(30)
            name_len, extra_len = struct.unpack("<HH", local[26:30])
            f.seek(info.header_offset + 30 + name_len + extra_len)
            version = np.lib.format.read_magic(f)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = read_header(f)
            if dtype.hasobject or fortran:
                raise ValueError(f"{path}: member {k} is not a plain C-order array")
            if mm is None:
                mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            out[k] = np.ndarray(shape, dtype=dtype, buffer=mm, offset=f.tell())
    return out


def truncate_frames(arrays: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """The first n frames of a shard's arrays (per-frame, actors and raw sensors cut too)."""
    r = int((arrays["raw_frame"] < n).sum()) if "raw_frame" in arrays else 0   # raw frames kept
    out = {}
    for k, v in arrays.items():
        if k in SHARD_SCALARS:
            out[k] = v
        elif k == "actors":
            out[k] = v[v["frame"] < n]
        elif k in ("raw_frame", *RAW_IMAGE_KEYS):
            out[k] = v[arrays["raw_frame"] < n]
        elif k == "lidar_offsets":
            out[k] = v[: r + 1]
        elif k == "lidar_points":
            out[k] = v[: int(arrays["lidar_offsets"][r])]
        else:
            out[k] = v[:n]
    return out


def actor_records(scene: Scene, frame: int) -> np.ndarray:
    """Every actor of `scene` (not the ego) as ACTOR_DTYPE records tagged with `frame`."""
    rec = np.zeros(len(scene.actors), dtype=ACTOR_DTYPE)
    if not scene.actors:
        return rec
    ego = scene.ego
    xy = np.array([[a.x, a.y] for a in scene.actors])
    yaw = np.array([a.yaw_rad for a in scene.actors])
    ego_xy = world_to_ego(xy, ego.xy, ego.yaw_rad)
    rec["frame"] = frame
    rec["actor_id"] = [a.actor_id for a in scene.actors]
    rec["kind"] = [ACTOR_KINDS.index(a.kind) for a in scene.actors]
    rec["parked"] = [a.parked for a in scene.actors]
    rec["x"], rec["y"], rec["yaw"] = xy[:, 0], xy[:, 1], yaw
    rec["x_ego"], rec["y_ego"] = ego_xy[:, 0], ego_xy[:, 1]
    rec["yaw_ego"] = wrap_angle(yaw - ego.yaw_rad)
    rec["speed"] = [a.speed_mps for a in scene.actors]
    rec["length"] = [a.length for a in scene.actors]
    rec["width"] = [a.width for a in scene.actors]
    rec["height"] = [a.height for a in scene.actors]
    return rec


# ----------------------------------------------------------------------------- manifest
def write_manifest(path: str | Path, manifest: dict) -> None:
    """`manifest.json` atomically, in the stable layout (sorted keys, one-space indent)."""
    # allow_nan=False: a NaN would be written as `NaN`, which is not JSON (the options are checked
    # before generation; this keeps a manifest that would be unreadable from being written at all).
    atomic.write_text(path, json.dumps(manifest, indent=1, sort_keys=True, allow_nan=False) + "\n")


def load_manifest(root: str | Path) -> dict:
    """The manifest of data set `root`, checked for format and fields."""
    root = Path(root)
    path = root / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(
            f"no {MANIFEST} in {root}: not a generated data set (or generation never finished a "
            f"shard); make it with: {repair_command(root, None, resume=False)}")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}); {rebuild_hint(root)}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or manifest.get("version") != FORMAT_VERSION:
        got = (manifest.get("format"), manifest.get("version")) if isinstance(manifest, dict) else (None, None)
        raise ValueError(f"{path} is format {got[0]!r} version {got[1]!r}; this code reads {FORMAT!r} "
                         f"version {FORMAT_VERSION}; {rebuild_hint(root)}")
    return manifest


def check_shard(root: Path, entry: dict, manifest: dict) -> None:
    """Raise FileNotFoundError/ValueError naming the shard when it is missing or its sha256
    differs from the manifest's (corrupt, truncated, or from another run); else return."""
    path = root / entry["file"]
    hint = fix_hint(root, manifest.get("config"))
    if not path.is_file():
        raise FileNotFoundError(f"shard {entry['file']} listed in {root / MANIFEST} is missing; {hint}")
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise ValueError(f"shard {path} is corrupt or truncated: its sha256 is {digest[:12]}..., the "
                         f"manifest says {entry['sha256'][:12]}...; {hint}")


def check_fields(root: Path, entry: dict, fields: dict, arrays: dict[str, np.ndarray], config: dict | None) -> None:
    """Raise ValueError naming the shard and the array when one of `fields` (manifest
    {name: {"shape", "dtype"}}) is absent from `arrays` or has another shape or dtype."""
    path = root / entry["file"]
    n = entry["frames"]
    hint = fix_hint(root, config)
    for name, spec in fields.items():
        if name not in arrays:
            raise ValueError(f"shard {path} has no array {name!r}; {hint}")
        want = (n, *spec["shape"])
        if arrays[name].shape != want or arrays[name].dtype != np.dtype(spec["dtype"]):
            raise ValueError(f"shard {path}: {name} is {arrays[name].dtype}{list(arrays[name].shape)}, "
                             f"the manifest says {spec['dtype']}{list(want)}; {hint}")
