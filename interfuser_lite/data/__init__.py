"""The minitown data set, a package: the shard format, generation, the torch Dataset, the CLI.

docs/DESIGN.md section 3; the data card is `datasets/README.md`. Modules: `config.py` (`GenerateConfig`,
its checks and defaults, the sample's config, the repair command), `format.py` (shards,
manifest, their checks), `chunks.py` (what chunk k drives, the drive), `generation.py`
(chunks in worker processes, the folder lock, resume, `make_sample`;
`CODE_MODULES`, the code fingerprint), `dataset.py` (`MinitownDataset`, augmentation, the
sampler, single frames), `cli.py` (`generate`, `sample`). Every public name is importable from
`interfuser_lite.data`; the contact sheet is drawn by `viz_frames.contact_sheet` (also here).

In short: the expert drives training routes, every 10th step (2 Hz) is saved; chunk k (one
route run, its seed from (seed, k) only) becomes shard `shard-{k:05d}.npz`, so a data set's bytes
do not depend on the worker count (`generation.py`). A shard is an `.npz` of per-frame arrays
with a fixed zip date; `manifest.json` lists every shard with its sha256 (`format.py`, where
the fields and their shapes are listed).
"""
from __future__ import annotations

from interfuser_lite.data.chunks import Chunk, chunk_plan, chunk_seed, drive_chunk, route_list  # noqa: F401
from interfuser_lite.data.cli import (  # noqa: F401
    add_commands,
    parse_towns,
    parse_weathers,
)
from interfuser_lite.data.config import (  # noqa: F401
    CLI_OPTIONS,
    COMPRESS_LEVEL,
    FORMAT,
    FORMAT_VERSION,
    MAX_CHUNK_FRAMES,
    SAMPLE_CHUNK_FRAMES,
    SAMPLE_FRAMES,
    SAMPLE_RAW_EVERY,
    SAVE_EVERY_STEPS,
    GenerateConfig,
    check_config,
    fix_hint,
    is_sample_config,
    rebuild_hint,
    repair_command,
    sample_config,
)
from interfuser_lite.data.dataset import (  # noqa: F401
    BRIGHTNESS,
    CONTRAST,
    LAMP_TOLERANCE,
    NIGHT_FACTOR,
    SATURATION,
    SCALE_RANGE,
    MinitownDataset,
    ShardShuffleSampler,
    augment_image,
    lamp_mask,
    load_frame,
    night_view,
    raw_indices,
    summarize,
)
from interfuser_lite.data.format import (  # noqa: F401
    ACTOR_DTYPE,
    COUNT_SATURATION,
    MANIFEST,
    RAW_IMAGE_KEYS,
    SHARD_PATTERN,
    SHARD_SCALARS,
    ZIP_DATE,
    actor_records,
    check_fields,
    check_shard,
    frame_fields,
    load_manifest,
    open_shard,
    raw_fields,
    read_shard,
    sha256_file,
    shard_config,
    truncate_frames,
    write_manifest,
    write_shard,
)
from interfuser_lite.data.generation import (  # noqa: F401
    CODE_MODULES,
    code_fingerprint,
    generate,
    make_sample,
    recover_shards,
)
from interfuser_lite.labels import density_objects  # noqa: F401
from interfuser_lite.world.weather import WEATHER_SPLITS, WEATHERS  # noqa: F401


def __getattr__(name: str):
    """`contact_sheet` lives in viz_frames (it draws); imported on first use so that reading data needs no
    matplotlib."""
    if name == "contact_sheet":
        from interfuser_lite.viz_frames import contact_sheet

        return contact_sheet
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
