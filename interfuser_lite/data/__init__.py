"""The minitown data set, a package: the shard format, generation, the torch Dataset, the CLI.

docs/DESIGN.md section 3; the data card is `datasets/README.md`. Modules: `format.py` (shards,
manifest, their checks), `generation.py` (chunks, worker processes, the folder lock, resume;
`CODE_MODULES`, the code fingerprint), `dataset.py` (`MinitownDataset`, augmentation, the
sampler, single frames), `cli.py` (`generate`, `sample`). Every name is importable from
`interfuser_lite.data`; the contact sheet is drawn by `viz.contact_sheet` (also here).

Generation. The expert drives training routes (random traffic and adversarial events
come with each route); every 10th step of the 20 Hz simulation (2 Hz) is saved. Work is
cut into *chunks*: chunk k is one route run = one shard `shard-{k:05d}.npz`, with its
town/route/weather chosen by cycling and its seed derived from (seed, k) only, so the
bytes of a data set do not depend on the number of worker processes. Chunks are taken in
order until `frames` are saved (the last shard is cut to make the total exact).

Shard format (a `.npz`: a zip of `.npy` members, written with a fixed zip date so the
same seed gives the same bytes). N frames, per-frame arrays with a leading N:

    front (N, 3, 112, 112) uint8      left, right, focus (N, 3, 64, 64) uint8
    lidar_counts (N, 2, 112, 112) uint8  LiDAR points per BEV cell [below, above the
                                      split height], saturated at 255; the model's
                                      3-channel histogram is `bev.counts_to_histogram`
    waypoints (N, 10, 2) float32 [m]  goal (N, 2) float32 [m]  speed (N,) float32 [m/s]
    density_map (N, 20, 20, 7) float32 SI units     traffic (N, 3) float32 {0, 1}
    ego_pose (N, 3) float64 [x m, y m, yaw rad] world   t_s (N,) float64 [s]
    actors (A,) structured ACTOR_DTYPE: every actor of every frame (`frame` says which)
    town, route, weather: () str     chunk, seed: () int64
  with --raw also, for the R frames listed in raw_frame (R,) int32 (every frame, or every
  `raw_every`-th: the committed sample keeps one in four to stay under 10 MB):
    rgb_front, rgb_left, rgb_right (R, 300, 400, 3) uint8
    lidar_points (P, 4) float32 (float16 in the sample) ego frame [m]; raw frame r is rows
    lidar_offsets[r]:lidar_offsets[r+1] of lidar_offsets (R + 1,) int64

`manifest.json` records the generation config, the per-frame fields' shapes and dtypes,
and each shard's file name, sha256 and frame count.
"""
from __future__ import annotations

from interfuser_lite.data.cli import (  # noqa: F401
    _cmd_generate,
    _cmd_sample,
    add_commands,
    parse_towns,
    parse_weathers,
)
from interfuser_lite.data.dataset import (  # noqa: F401
    _ITEM_KEYS,
    BRIGHTNESS,
    CONTRAST,
    SATURATION,
    SCALE_RANGE,
    MinitownDataset,
    ShardShuffleSampler,
    augment_image,
    load_frame,
    raw_indices,
    summarize,
)
from interfuser_lite.data.format import (  # noqa: F401
    ACTOR_DTYPE,
    COMPRESS_LEVEL,
    COUNT_SATURATION,
    FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    MAX_CHUNK_FRAMES,
    RAW_IMAGE_KEYS,
    SAVE_EVERY_STEPS,
    SHARD_PATTERN,
    SHARD_SCALARS,
    ZIP_DATE,
    _fix_hint,
    _rebuild_hint,
    actor_records,
    check_fields,
    check_shard,
    frame_fields,
    load_manifest,
    open_shard,
    raw_fields,
    read_shard,
    sha256_file,
    truncate_frames,
    write_manifest,
    write_shard,
)
from interfuser_lite.data.generation import (  # noqa: F401
    CODE_MODULES,
    LOCK_FILE,
    SAMPLE_CHUNK_FRAMES,
    SAMPLE_FRAMES,
    SAMPLE_RAW_EVERY,
    Chunk,
    GenerateConfig,
    _generate_locked,
    _lock_folder,
    _new_manifest,
    _round_robin,
    _run_chunk,
    chunk_plan,
    chunk_seed,
    code_fingerprint,
    drive_chunk,
    generate,
    recover_shards,
    route_list,
    sample_config,
)
from interfuser_lite.labels import density_objects  # noqa: F401
from interfuser_lite.world.weather import WEATHER_SPLITS, WEATHERS  # noqa: F401


def __getattr__(name: str):
    """`contact_sheet` lives in viz (it draws); imported on first use so that reading data needs no matplotlib."""
    if name == "contact_sheet":
        from interfuser_lite.viz import contact_sheet

        return contact_sheet
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
