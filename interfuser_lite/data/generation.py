"""Generating a minitown data set: the expert drives, chunks become shards (docs/DESIGN.md section 3).

Generation. The expert drives training routes (random traffic and adversarial events
come with each route); every 10th step of the 20 Hz simulation (2 Hz) is saved. Work is
cut into *chunks* (`chunks.py`): chunk k is one route run = one shard `shard-{k:05d}.npz`, with its
town/route/weather chosen by cycling and its seed derived from (seed, k) only, so the
bytes of a data set do not depend on the number of worker processes. Chunks are taken in
order until `frames` are saved (the last shard is cut to make the total exact).

Processes: chunks run in forked workers; the folder lock (`atomic.folder_lock`, which every
writer of a folder takes) keeps two runs out of one folder; a killed run resumes from its
verified shards (`recover_shards` rebuilds an unreadable or lost manifest from the shards that
prove, by the config each one carries, that they belong to this very data set).

Nothing a user made is deleted: `generate` writes only into a new or empty folder or its own
data set (with --resume), and removes only its own partial files; `make_sample` regenerates
in place only a sample made by an older version of the code.
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import re
import zipfile
from dataclasses import asdict, replace
from itertools import count
from pathlib import Path

import numpy as np

from interfuser_lite import atomic
from interfuser_lite.data.chunks import Chunk, chunk_plan, drive_chunk, route_list
from interfuser_lite.data.config import (
    FORMAT,
    FORMAT_VERSION,
    GenerateConfig,
    check_config,
    is_sample_config,
    repair_command,
    sample_config,
)
from interfuser_lite.data.format import (
    ACTOR_DTYPE,
    MANIFEST,
    SHARD_PATTERN,
    check_fields,
    check_shard,
    frame_fields,
    load_manifest,
    raw_fields,
    read_shard,
    sha256_file,
    shard_config,
    truncate_frames,
    write_manifest,
    write_shard,
)

# The modules whose code decides a shard's bytes: a change to any of them makes a new data set.
CODE_MODULES = ("world", "sensors", "bev.py", "preprocess.py", "labels.py", "data")


def code_fingerprint() -> str:
    """sha256 (first 16 hex digits) of the source of CODE_MODULES, so `--resume` never mixes
    shards made by different versions of the simulator, sensors or labels."""
    pkg = Path(__file__).resolve().parents[1]   # interfuser_lite/
    h = hashlib.sha256()
    for name in CODE_MODULES:
        for f in sorted((pkg / name).rglob("*.py")) if (pkg / name).is_dir() else [pkg / name]:
            h.update(f.relative_to(pkg).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def _run_chunk(cfg: GenerateConfig, chunk: Chunk, out_dir: str, driver=None) -> tuple[int, str, int]:
    """Worker: drive one chunk, write it to a tmp file; (index, tmp path, frames)."""
    arrays = (driver or drive_chunk)(cfg, chunk)
    arrays["config"] = np.array(shard_config(asdict(cfg)))   # the shard's proof of which data set it is
    tmp = Path(out_dir) / (SHARD_PATTERN.format(chunk.index) + ".part")
    write_shard(tmp, arrays, cfg.compress_level)
    return chunk.index, str(tmp), int(len(arrays["t_s"]))


def _new_manifest(cfg: GenerateConfig) -> dict:
    fields = {k: {"shape": list(s), "dtype": d} for k, (s, d) in frame_fields(cfg.preset).items()}
    raw = {k: {"shape": list(s), "dtype": d} for k, (s, d) in raw_fields(cfg.preset).items()} if cfg.raw else {}
    return {"format": FORMAT, "version": FORMAT_VERSION, "config": asdict(cfg), "fields": fields, "raw_fields": raw,
            "actor_dtype": [list(x) for x in ACTOR_DTYPE.descr], "shards": [], "total_frames": 0,
            "complete": False}


def generate(cfg: GenerateConfig, out: str | Path, workers: int = 1, resume: bool = False,
             progress: bool = True, driver=None, stats: dict | None = None) -> dict:
    """Generate (or, with resume, finish) the data set `out`; returns its manifest.

    Chunks are consumed in index order whatever finishes first, so shard k and the
    manifest are the same for any worker count. Each shard is written to a `.part` file
    and renamed when accepted; the manifest is rewritten (atomically) after every shard,
    so a killed run leaves whole shards only, and `resume` verifies their sha256 and
    carries on (a shard that fails verification is generated again).
    `out` must be new, empty, or this data set (with resume): a folder holding other files or
    another data set is refused (ValueError) before anything in it changes. The folder lock
    (`atomic.folder_lock`) is held throughout; the manifest records the code fingerprint.
    `driver(cfg, chunk) -> arrays` replaces `drive_chunk` (tests; a module-level function).
    stats: if given, receives {"frames_generated": frames driven by this call} (a resumed run
    counts only what it had to make again, repaired shards included).
    """
    check_config(cfg)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    cfg = replace(cfg, code=code_fingerprint())
    out = _make_folder(out)
    with atomic.folder_lock(out, f"generate --out {out}"):
        return _generate_locked(cfg, out, workers, resume, progress, driver, {} if stats is None else stats)


def _make_folder(out: str | Path) -> Path:
    """`out` as a folder, created when new; ValueError (one line) when it is a file or cannot be made."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder; choose a folder name (a new folder is created)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"--out {out} cannot be created ({err.strerror}); choose a folder you can write") from None
    return out


# What `generate` writes in its folder: shards, their partial files, the manifest, its backups, the lock.
_OWN_FILE = re.compile(r"shard-\d{5}\.npz(\.part)?(\.tmp)?|manifest\.json(\.tmp|\.damaged(-\d+)?)?|"
                       + re.escape(atomic.LOCK_FILE))
# ... and of those, the leftovers of a killed run, never part of the data set.
_PARTIAL_FILE = re.compile(r"shard-\d{5}\.npz(\.part(\.tmp)?|\.tmp)|manifest\.json\.tmp")


def _remove_partial_files(out: Path) -> None:
    for path in out.iterdir():
        if _PARTIAL_FILE.fullmatch(path.name):
            path.unlink()


def _free_name(path: Path) -> Path:
    """`path`, or `path-1`, `path-2`, ... : the first that does not exist (a backup never overwrites one)."""
    candidate = path
    for i in count(1):
        if not candidate.exists():
            return candidate
        candidate = path.with_name(f"{path.name}-{i}")
    raise AssertionError("unreachable")


# Options `generate` takes on the command line, by config field; the others keep their defaults there.
def _other_config(out: Path, what: str, old: dict, new: dict) -> str:
    """The one-line refusal for `what` (a data set or a shard) made with config `old`, not `new`."""
    diff = {k: (old.get(k), new.get(k)) for k in sorted(set(old) | set(new))
            if k != "code" and old.get(k) != new.get(k)}
    return (f"--resume: {what} was generated with another config (old, new): {diff}; to continue it use "
            f"its own options: {repair_command(out, old)}, or choose another --out")


def recover_shards(cfg: GenerateConfig, out: Path, routes: list[tuple[str, str]]) -> dict[int, dict]:
    """Manifest entries {chunk: entry} of the shards in `out` that verify without a manifest.

    A shard verifies when its zip members pass their CRC checks, its `config` member is this
    config (`format.shard_config`: every option that decides the bytes), it holds every per-frame
    field with this config's shapes and dtypes, and its town, route, weather, chunk and seed are
    those `chunk_plan(cfg, k)` gives for its file name: what this command would write there. A
    shard that cannot be read is left to be generated again. A readable shard of another config,
    or one that records none (made before shards carried their config), raises ValueError and
    nothing is changed: generating it again would destroy a shard of another data set. (The code
    fingerprint is in the manifest only, so a shard made by another version of the code with this
    config cannot be told apart.)
    """
    fields = {k: {"shape": list(sh), "dtype": d} for k, (sh, d) in frame_fields(cfg.preset).items()}
    want = shard_config(asdict(cfg))
    found: dict[int, dict] = {}
    for path in sorted(out.glob("shard-*.npz")):
        try:
            k = int(path.stem.split("-")[1])
            with zipfile.ZipFile(path) as z:
                if z.testzip() is not None:
                    continue
            with np.load(path, allow_pickle=False) as f:
                arrays = {name: f[name] for name in f.files}
            theirs = json.loads(str(arrays["config"])) if "config" in arrays else None
        except (ValueError, KeyError, OSError, zipfile.BadZipFile, EOFError, IndexError):
            continue
        if theirs is None:
            raise ValueError(f"{path} records no config (made by an older version of the code), so it cannot be "
                             f"proven to belong to this data set; move the shards out of {out} or delete them, "
                             f"then generate again")
        if shard_config(theirs) != want:
            raise ValueError(_other_config(out, f"shard {path}", theirs, asdict(cfg)))
        c = chunk_plan(cfg, k, routes)
        ident = (str(arrays["town"]), str(arrays["route"]), str(arrays["weather"]), int(arrays["chunk"]),
                 int(arrays["seed"]))
        if ident != (c.town, c.route, c.weather, c.index, c.seed):
            continue
        entry = {"file": path.name, "chunk": k, "sha256": sha256_file(path), "frames": int(len(arrays["t_s"])),
                 "town": c.town, "route": c.route, "weather": c.weather, "seed": c.seed,
                 "bytes": path.stat().st_size}
        try:
            check_fields(out, entry, fields, arrays, None)
        except ValueError:
            continue
        found[k] = entry
    return found


def _shards_to_keep(cfg: GenerateConfig, out: Path, resume: bool, manifest: dict) -> dict[int, dict]:
    """{chunk: manifest entry} of the shards already in `out` that this run keeps (verified, same
    config and code); refuses, changing nothing, a folder of other files or another data set, of
    another config or code, and one of this data set without --resume."""
    path = out / MANIFEST
    if not path.exists():
        foreign = sorted(p.name for p in out.iterdir() if not _OWN_FILE.fullmatch(p.name))
        if foreign:
            raise ValueError(f"--out {out} is not empty and holds no data set ({', '.join(foreign[:3])}"
                             f"{', ...' if len(foreign) > 3 else ''}); choose a new or empty folder")
        shards = sorted(out.glob("shard-*.npz"))
        if not shards:
            return {}
        if not resume:
            raise ValueError(f"{out} holds {len(shards)} shard(s) but no {MANIFEST}; pass --resume to rebuild it "
                             f"from the shards made with these options, or choose another --out")
        done = recover_shards(cfg, out, route_list(cfg))
        print(f"{path} was missing: rebuilt from the {len(done)} shard(s) made with this config; the others "
              f"are generated again", flush=True)
        return done
    if not resume:
        raise ValueError(f"{out} already holds a data set; pass --resume to continue it, or "
                         f"choose another --out / delete the folder to start over")
    try:
        old = load_manifest(out)
    except ValueError:   # truncated, not JSON, or another format: rebuild it from the shards
        done = recover_shards(cfg, out, route_list(cfg))   # refuses shards of another data set
        damaged = _free_name(out / (MANIFEST + ".damaged"))
        os.replace(path, damaged)
        print(f"{path} was unreadable (kept as {damaged.name}): rebuilt from the {len(done)} shard(s) made "
              f"with this config; the others are generated again", flush=True)
        return done
    if old["config"].get("code") != cfg.code and {**old["config"], "code": cfg.code} == manifest["config"]:
        raise ValueError(f"--resume: {out} was generated by another version of the code ({CODE_MODULES} "
                         f"changed since); its shards would not match new ones. Delete {out} to "
                         f"regenerate it, or use it as it is")
    if old["config"] != manifest["config"]:
        raise ValueError(_other_config(out, str(out), old["config"], manifest["config"]))
    done: dict[int, dict] = {}
    for entry in old["shards"]:
        try:
            check_shard(out, entry, old)
            done[entry["chunk"]] = entry
        except (ValueError, FileNotFoundError):
            pass   # missing or corrupt: generated again below
    return done


def _generate_locked(cfg: GenerateConfig, out: Path, workers: int, resume: bool, progress: bool,
                     driver, stats: dict) -> dict:
    from tqdm import tqdm

    manifest = _new_manifest(cfg)
    done = _shards_to_keep(cfg, out, resume, manifest)
    _remove_partial_files(out)   # only once the folder is known to be this data set's
    routes = route_list(cfg)
    entries: list[dict] = []
    total = 0
    stats["frames_generated"] = 0
    bar = tqdm(total=cfg.frames, unit="frame", desc=f"generate {out.name}", disable=not progress)
    # Workers are forked (they inherit the imported world); terminate() at the end stops
    # speculative chunks past the target at once instead of waiting for their routes.
    pool = multiprocessing.get_context("fork").Pool(workers) if workers > 1 else None
    pending: dict[int, multiprocessing.pool.AsyncResult] = {}
    empty_runs = 0
    next_submit = 0

    def submit_ahead(k: int) -> None:
        nonlocal next_submit
        next_submit = max(next_submit, k)
        # Keep every worker busy with the next chunks not yet on disk.
        while pool is not None and len(pending) < 2 * workers:
            if next_submit not in done and next_submit not in pending:
                pending[next_submit] = pool.apply_async(
                    _run_chunk, (cfg, chunk_plan(cfg, next_submit, routes), str(out), driver))
            next_submit += 1

    try:
        for k in count():
            if total >= cfg.frames:
                break
            submit_ahead(k)
            if k in done:
                entry = done[k]
            else:
                if pool is not None:
                    _, tmp, n = pending.pop(k).get()
                else:
                    _, tmp, n = _run_chunk(cfg, chunk_plan(cfg, k, routes), str(out), driver)
                tmp = Path(tmp)
                final = out / SHARD_PATTERN.format(k)
                if total + n > cfg.frames:   # the last shard: cut to the exact total
                    n = cfg.frames - total
                    write_shard(tmp, truncate_frames(read_shard(tmp), n), cfg.compress_level)
                os.replace(tmp, final)
                c = chunk_plan(cfg, k, routes)
                stats["frames_generated"] += n
                entry = {"file": final.name, "chunk": k, "sha256": sha256_file(final), "frames": n,
                         "town": c.town, "route": c.route, "weather": c.weather, "seed": c.seed,
                         "bytes": final.stat().st_size}
            entries.append(entry)
            total += entry["frames"]
            manifest["shards"] = entries
            manifest["total_frames"] = total
            write_manifest(out / MANIFEST, manifest)
            bar.update(entry["frames"])
            empty_runs = 0 if entry["frames"] else empty_runs + 1
            if empty_runs > 50:
                raise RuntimeError("generation is not producing frames: 50 route runs in a row came back empty")
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
        _remove_partial_files(out)
    manifest["complete"] = True
    write_manifest(out / MANIFEST, manifest)
    return manifest


def make_sample(out: str | Path, workers: int = 1, progress: bool = True, driver=None) -> dict:
    """Make, finish or bring up to date the committed sample (`sample_config`) in `out`; its manifest.

    The folder lock is taken before anything in `out` is read. A sample of this code is verified
    and finished (as `generate --resume`); a sample made by an older version of the code
    (`is_sample_config`) is regenerated in place, naming the files it removes (the sample's update
    path: same seed, the frames of this code). Any other data set, or a folder of other files, is
    refused with ValueError and left as it was.
    """
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    cfg = replace(sample_config(), code=code_fingerprint())
    out = _make_folder(out)
    with atomic.folder_lock(out, f"sample --out {out}"):
        try:
            old = load_manifest(out)["config"] if (out / MANIFEST).is_file() else None
        except ValueError:
            old = None   # damaged: resumed below, adopting only the shards that prove they are this sample's
        if old is not None and old != asdict(cfg):
            if not is_sample_config(old):
                raise ValueError(f"{out} holds another data set, not the sample (it was made by "
                                 f"`{repair_command(out, old, resume=False)}`); choose another --out for the "
                                 f"sample (the course reads datasets/sample)")
            shards = sorted(out.glob("shard-*.npz"))
            print(f"{out} is a sample made by another version of the code: regenerating it (removing {MANIFEST} "
                  f"and {len(shards)} shard(s): {', '.join(p.name for p in shards)})", flush=True)
            for path in [out / MANIFEST, *shards]:
                path.unlink()
        return _generate_locked(cfg, out, workers, True, progress, driver, {})
