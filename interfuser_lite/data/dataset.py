"""The minitown data set for training: the torch Dataset with augmentation, its sampler, and
reading single frames (docs/DESIGN.md sections 3 and 5).
"""
from __future__ import annotations

import zipfile
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from interfuser_lite import labels
from interfuser_lite.data.config import fix_hint, repair_command
from interfuser_lite.data.format import (
    MANIFEST,
    RAW_IMAGE_KEYS,
    SHARD_SCALARS,
    check_fields,
    check_shard,
    load_manifest,
    open_shard,
    read_shard,
)

try:
    import torch
    from torch.utils.data import Dataset, Sampler
except ImportError:  # pragma: no cover - torch is in environment.txt
    torch = None
    Dataset, Sampler = object, object

_ITEM_KEYS = ("front", "left", "right", "focus", "lidar_counts", "goal", "goal_next", "speed", "waypoints",
              "density_map", "traffic")
SCALE_RANGE = (0.9, 1.1)        # random scaling of the camera crops (docs/DESIGN.md section 5)
BRIGHTNESS, CONTRAST, SATURATION = 0.2, 0.2, 0.2   # colour jitter: factors in [1 - x, 1 + x]
NIGHT_FACTOR = (0.15, 0.5)      # `night`: a frame's views darkened as one, to the held-out dusk-night light
LAMP_TOLERANCE = 30             # a pixel within this (max over RGB, of 255) of a lit lamp's colour is a lamp
_NIGHT_STREAM = 1               # the night draws' own rng stream, so night = 0 leaves the others as they were
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)   # ITU-R 601 grey


class MinitownDataset(Dataset):
    """Frames of a generated data set as dicts of tensors for the model.

    root: a folder with manifest.json and shards. split: "train" turns on augmentation
    (random scaling 0.9-1.1 of each camera crop about its centre, colour jitter),
    anything else ("val", "test", "eval") leaves the images as recorded; `augment`
    overrides. Augmentation is seeded by (seed, epoch, index): call `set_epoch`. `night` (not in
    the paper, default 0): the share of augmented frames whose views are all darkened by one factor
    in NIGHT_FACTOR, the lit lamps kept (`night_view`).
    A set whose manifest is not `complete` (its `generate` was stopped) is refused with the
    command that finishes it. Shards are opened lazily and kept in an LRU of `max_open_shards`; each shard's sha256,
    shapes and dtypes are checked when it is first opened. Uncompressed shards (the
    default of `generate`) are memory-mapped, so any sampler is fast; for compressed
    ones (the sample) an open shard is decompressed into memory, and
    `ShardShuffleSampler` (shard by shard, shuffled) keeps a small LRU warm.

    Item: {"front": (3, 112, 112), "left", "right", "focus": (3, 64, 64) float32 ImageNet-
    normalised, "lidar": (3, 112, 112) float32 BEV histogram, "goal", "goal_next": (2,) [m]
    ego (the target point and the goal after it), "speed": () [m/s], "waypoints": (10, 2) [m]
    ego, "density": (20, 20, 7) normalised (labels.normalize_density), "traffic": (3,) {0, 1}}.
    """

    def __init__(self, root: str | Path, split: str = "train", augment: bool | None = None,
                 seed: int = 0, max_open_shards: int = 64, clip: float | None = None, night: float = 0.0) -> None:
        self.root = Path(root)
        self.manifest = load_manifest(self.root)
        if not self.manifest.get("complete"):
            # A killed `generate` leaves whole shards and a manifest that says so; training on the
            # first part of a set would silently drop towns, weathers and routes that come later.
            config = self.manifest.get("config") or {}
            raise ValueError(f"{self.root} is incomplete ({self.manifest.get('total_frames', 0)} of "
                             f"{config.get('frames', '?')} frames: its generation was stopped); finish it with: "
                             f"{repair_command(self.root, config or None)}")
        self.shards = [s for s in self.manifest["shards"] if s["frames"] > 0]
        if not self.shards:
            raise ValueError(f"{self.root} has no frames; {fix_hint(self.root, self.manifest.get('config'))}")
        for key in _ITEM_KEYS:
            if key not in self.manifest["fields"]:
                raise ValueError(f"{self.root / MANIFEST} lists no field {key!r}; "
                                 f"{fix_hint(self.root, self.manifest.get('config'))}")
        self.augment = (split == "train") if augment is None else augment
        if not 0.0 <= night <= 1.0:
            raise ValueError(f"night is the share of augmented frames darkened, in [0, 1]; got {night}")
        self.night = night
        self.seed, self.epoch = seed, 0
        self.max_open_shards = max_open_shards
        from interfuser_lite.bev import CLIP

        self.clip = CLIP if clip is None else clip
        self.offsets = np.concatenate([[0], np.cumsum([s["frames"] for s in self.shards])])
        self._open: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._verified: set[int] = set()

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getstate__(self) -> dict:
        # DataLoader workers (spawn) and DDP copies get the index, not the open memory maps.
        return {**self.__dict__, "_open": OrderedDict()}

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def locate(self, index: int) -> tuple[int, int]:
        """(shard number, frame within it) of a data-set index."""
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} frames")
        s = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return s, index - int(self.offsets[s])

    def shard_arrays(self, s: int) -> dict[str, np.ndarray]:
        """The model arrays of shard s (verified on first open, cached in the LRU)."""
        if s in self._open:
            self._open.move_to_end(s)
            return self._open[s]
        entry = self.shards[s]
        path = self.root / entry["file"]
        if s not in self._verified:   # existence and sha256, once per shard
            check_shard(self.root, entry, self.manifest)
            self._verified.add(s)
        try:
            arrays = open_shard(path, _ITEM_KEYS)
        except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as err:
            raise ValueError(f"shard {path} cannot be read ({type(err).__name__}: {err}); "
                             f"{fix_hint(self.root, self.manifest.get('config'))}") from None
        fields = {k: v for k, v in self.manifest["fields"].items() if k in _ITEM_KEYS}
        check_fields(self.root, entry, fields, arrays, self.manifest.get("config"))
        self._open[s] = arrays
        while len(self._open) > self.max_open_shards:
            self._open.popitem(last=False)
        return arrays

    def __getitem__(self, index: int) -> dict:
        from interfuser_lite.bev import counts_to_histogram
        from interfuser_lite.preprocess import to_model_input

        s, j = self.locate(int(index))
        a = self.shard_arrays(s)
        views = {v: torch.from_numpy(a[v][j].astype(np.float32)) for v in ("front", "left", "right", "focus")}
        if self.augment:
            # Not in the paper: a share of the frames made a night (no training weather is darker
            # than 0.6 of noon), before the camera's jitter. Its draws have their own stream, so
            # night = 0 leaves every frame's augmentation as it was.
            if self.night > 0:
                night_rng = np.random.default_rng([self.seed, self.epoch, int(index), _NIGHT_STREAM])
                if night_rng.uniform() < self.night:
                    f = night_rng.uniform(*NIGHT_FACTOR)
                    views = {v: night_view(img, f) for v, img in views.items()}
            rng = np.random.default_rng([self.seed, self.epoch, int(index)])
            views = {v: augment_image(img, rng) for v, img in views.items()}
        item = to_model_input(views)
        item["lidar"] = torch.from_numpy(counts_to_histogram(a["lidar_counts"][j], clip=self.clip))
        item["goal"] = torch.from_numpy(a["goal"][j].copy())
        item["goal_next"] = torch.from_numpy(a["goal_next"][j].copy())
        item["speed"] = torch.tensor(float(a["speed"][j]), dtype=torch.float32)
        item["waypoints"] = torch.from_numpy(a["waypoints"][j].copy())
        item["density"] = torch.from_numpy(labels.normalize_density(a["density_map"][j]))
        item["traffic"] = torch.from_numpy(a["traffic"][j].copy())
        return item


def lamp_mask(img: "torch.Tensor") -> "torch.Tensor":
    """(H, W) bool: the pixels of a view (3, H, W) in [0, 255] that show a lit traffic-light lamp,
    within LAMP_TOLERANCE of one of the renderer's lit lamp colours (sensors/materials.py)."""
    from interfuser_lite.sensors.materials import LAMP_LIT_RGB

    colours = torch.tensor(list(LAMP_LIT_RGB.values()), dtype=img.dtype)[:, :, None, None]   # (3, 3, 1, 1)
    return ((img[None] - colours).abs().amax(dim=1) <= LAMP_TOLERANCE).any(dim=0)


def night_view(img: "torch.Tensor", factor: float) -> "torch.Tensor":
    """A view (3, H, W) in [0, 255] as a night would show it: every pixel times `factor`, except the
    lit lamps, which glow whatever the ambient light (the renderer draws them emissive). Darkening
    the lamps too would make a lit red lamp look like a stop sign at dusk."""
    return torch.where(lamp_mask(img)[None], img, img * factor)


def augment_image(img: "torch.Tensor", rng: np.random.Generator) -> "torch.Tensor":
    """Training augmentation of one view (3, H, W) float in [0, 255] (docs/DESIGN.md section 5).

    Random scale s in [0.9, 1.1] about the centre (bilinear resize to round(s*H), then centre
    crop or zero-pad back to H x W), then colour jitter: brightness, contrast (about the mean
    grey), saturation (about each pixel's grey), each a factor in [1 - 0.2, 1 + 0.2].
    """
    C, H, W = img.shape
    s = rng.uniform(*SCALE_RANGE)
    h, w = max(1, round(H * s)), max(1, round(W * s))
    # OpenCV's bilinear resize (half-pixel centres, as torch's align_corners=False), plane by plane:
    # 7x faster than F.interpolate on these small views, and the loader shares the trainer's cores.
    planes = np.ascontiguousarray(img.numpy(), dtype=np.float32)   # cv2 writes into dst only when the types agree
    x = np.empty((C, h, w), dtype=np.float32)
    for k in range(C):
        cv2.resize(planes[k], (w, h), dst=x[k], interpolation=cv2.INTER_LINEAR)
    if h >= H:   # zoom in: centre crop
        top, left = (h - H) // 2, (w - W) // 2
        x = x[:, top:top + H, left:left + W]
    else:        # zoom out: centre pad with black
        top, left = (H - h) // 2, (W - w) // 2
        x, small = np.zeros((C, H, W), dtype=np.float32), x
        x[:, top:top + h, left:left + w] = small
    b, c, sat = (rng.uniform(1 - j, 1 + j) for j in (BRIGHTNESS, CONTRAST, SATURATION))
    # The three jitters in turn - x *= b; x = (x - mean grey) c + mean grey; x = grey + (x - grey) sat -
    # are one affine map of the pixel and its grey g (the luma weights sum to 1, so each step moves
    # g as it moves x): x' = sat c b x + (1 - sat) c b g + (1 - c) b mean(g).
    grey = (_LUMA @ x.reshape(C, H * W)).reshape(H, W)
    out = (sat * c * b) * x + ((1 - sat) * c * b) * grey + np.float32((1 - c) * b * grey.mean())
    return torch.from_numpy(np.clip(out, 0.0, 255.0, out=out))


class ShardShuffleSampler(Sampler):
    """Indices shard by shard: shards in a random order, frames shuffled within each.

    Keeps `MinitownDataset`'s LRU warm (one shard open at a time per DataLoader worker
    stream) while still visiting the data set in a different order every epoch.
    """

    def __init__(self, dataset: MinitownDataset, seed: int = 0) -> None:
        self.offsets = dataset.offsets
        self.seed, self.epoch = seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __iter__(self):
        rng = np.random.default_rng([self.seed, self.epoch])
        for s in rng.permutation(len(self.offsets) - 1):
            lo, hi = int(self.offsets[s]), int(self.offsets[s + 1])
            yield from (lo + rng.permutation(hi - lo)).tolist()


def load_frame(root: str | Path, index: int) -> dict[str, np.ndarray]:
    """Every stored array of frame `index` of data set `root`, numpy, unnormalised: the
    per-frame fields, that frame's actor list, and the raw images and point cloud
    ("rgb_front", ..., "lidar_points" (P, 4) float32) when the set kept them for it."""
    ds = MinitownDataset(root, split="eval")
    s, j = ds.locate(index)
    path = ds.root / ds.shards[s]["file"]
    check_shard(ds.root, ds.shards[s], ds.manifest)
    a = read_shard(path)
    frame = {}
    for k, v in a.items():
        if k in SHARD_SCALARS:
            frame[k] = v.item()
        elif k == "actors":
            frame[k] = v[v["frame"] == j]
        elif k not in ("raw_frame", "lidar_points", "lidar_offsets", *RAW_IMAGE_KEYS):
            frame[k] = v[j]
    if "raw_frame" in a and j in a["raw_frame"]:
        r = int(np.flatnonzero(a["raw_frame"] == j)[0])
        for k in RAW_IMAGE_KEYS:
            frame[k] = a[k][r]
        start, end = int(a["lidar_offsets"][r]), int(a["lidar_offsets"][r + 1])
        frame["lidar_points"] = a["lidar_points"][start:end].astype(np.float32)
    return frame


def raw_indices(root: str | Path) -> list[int]:
    """Data-set indices of the frames of `root` that kept raw sensors (for `load_frame`)."""
    ds = MinitownDataset(root, split="eval")
    out = []
    for s, entry in enumerate(ds.shards):
        check_shard(ds.root, entry, ds.manifest)
        with np.load(ds.root / entry["file"], allow_pickle=False) as npz:
            if "raw_frame" in npz.files:
                out += (int(ds.offsets[s]) + npz["raw_frame"]).tolist()
    return out


def summarize(root: str | Path) -> dict:
    """Label statistics of data set `root` (for the data card): frames and bytes, frames per
    town and weather, rate of each traffic label, density-map occupancy, speed."""
    ds = MinitownDataset(root, split="eval")
    towns: dict[str, int] = {}
    weathers: dict[str, int] = {}
    traffic, occupied, speed = [], [], []
    for s, entry in enumerate(ds.shards):
        towns[entry["town"]] = towns.get(entry["town"], 0) + entry["frames"]
        weathers[entry["weather"]] = weathers.get(entry["weather"], 0) + entry["frames"]
        a = ds.shard_arrays(s)
        traffic.append(np.asarray(a["traffic"]))
        occupied.append((np.asarray(a["density_map"][..., 0]) > 0).sum(axis=(1, 2)))
        speed.append(np.asarray(a["speed"]))
    traffic, occupied, speed = np.concatenate(traffic), np.concatenate(occupied), np.concatenate(speed)
    return {
        "frames": len(ds), "shards": len(ds.shards),
        "megabytes": round(sum((ds.root / e["file"]).stat().st_size for e in ds.shards) / 1e6, 1),
        "frames_per_town": towns, "frames_per_weather": weathers,
        "traffic_positive_rate": {n: round(float(traffic[:, i].mean()), 4) for i, n in enumerate(labels.TRAFFIC_NAMES)},
        "occupied_cells_mean": round(float(occupied.mean()), 2),
        "frames_with_objects": round(float((occupied > 0).mean()), 4),
        "speed_mps_mean": round(float(speed.mean()), 2), "stationary_frames": round(float((speed < 0.1).mean()), 4),
    }
