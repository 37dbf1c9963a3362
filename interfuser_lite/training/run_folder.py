"""A training run's folder, claimed before anything is written: `train --out OUT` never replaces a run.

`claim_run_folder(out, resume, force)` is the context manager `train` holds for the whole run:

- OUT must be a folder (or not exist yet: it is made, and removed again if the run fails
  before writing anything, so a failed start leaves no empty run folder);
- it takes the project's one folder lock (`atomic.folder_lock`), so a second `train` into
  the same OUT fails at once with one line naming the first;
- without `--resume`, a folder that holds a run (any of RUN_FILES) is refused with one line
  that gives the three ways on: `--resume`, another `--out`, or `--force`, which moves
  every file of the old run into the sibling folder `OUT.bak-<time>` (nothing is deleted).

Then, before the first step, `verify_shards` checks every shard of both input sets against its
manifest (`train` and `validate`).
"""
from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from interfuser_lite import atomic

# Any of these in a folder: it holds a run (`training/trainer.py`'s module docstring lists what a run writes).
RUN_FILES = ("last.pt", "best.pt", "model.pt", "metrics.json", "config.json", "log.txt")


def run_step(out: Path) -> str:
    """How far the run in `out` got, for a message: "step N" from last.pt, else "no checkpoint"."""
    from interfuser_lite.model.checkpoint import read_checkpoint

    if not (out / "last.pt").is_file():
        return "no checkpoint"
    try:
        return f"step {read_checkpoint(out / 'last.pt').get('step', '?')}"
    except ValueError:   # a damaged last.pt is still the user's run: say so, do not fail here
        return "last.pt unreadable"


def check_out_path(out: Path, flag: str = "--out") -> None:
    """Raise ValueError when `out` exists and is not a folder, or its parent is not one."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{flag} {out} is a file, not a folder; choose another {flag}")
    parent = next((p for p in out.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise ValueError(f"{flag} {out}: {parent} is a file, not a folder; choose another {flag}")


def backup_name(out: Path) -> Path:
    """A free sibling `OUT.bak-<YYYYmmdd-HHMMSS>` (a suffix -2, -3, ... when that is taken)."""
    base = out.with_name(f"{out.name}.bak-{time.strftime('%Y%m%d-%H%M%S')}")
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def move_run_aside(out: Path) -> Path:
    """Move every entry of `out` except the lock file into a new `OUT.bak-<time>`; returns that folder."""
    backup = backup_name(out)
    backup.mkdir()
    for entry in sorted(out.iterdir()):
        if entry.name != atomic.LOCK_FILE:
            shutil.move(str(entry), str(backup / entry.name))
    return backup


@contextmanager
def claim_run_folder(out: str | Path, resume: bool, force: bool, command: str = "train") -> Iterator[Path | None]:
    """Hold OUT for one run (see the module docstring). Yields the backup folder `--force` made, or None.

    Raises ValueError (atomic.FolderBusy, too) before anything in OUT changed when it is a file,
    is being written by another command, or holds a run that neither --resume nor --force allows.
    """
    out = Path(out)
    check_out_path(out)
    made = [d for d in (out, *out.parents) if not d.exists()]   # the folders mkdir makes, deepest first
    out.mkdir(parents=True, exist_ok=True)
    try:
        with atomic.folder_lock(out, command):
            held = [name for name in RUN_FILES if (out / name).exists()]
            backup = None
            if held and not resume:
                if not force:
                    raise ValueError(
                        f"{out} holds a run ({run_step(out)}); resume it with --resume, choose another --out, "
                        f"or pass --force to replace it (the old run is moved to {out}.bak-<time>)")
                backup = move_run_aside(out)
            yield backup
    except BaseException:
        # A start that failed (or a run stopped) before writing anything leaves no empty folder behind.
        for folder in made:
            if not folder.is_dir() or any(folder.iterdir()):
                break
            os.rmdir(folder)
        raise


def verify_shards(name: str, dataset) -> None:
    """Every shard of a generated set (a MinitownDataset) against its manifest's sha256, before the first
    step: a corrupt validation shard then costs seconds, not the epoch of steps before the first validation.
    The set's reader has already refused an unfinished one (`complete: false`). A progress bar shows after
    3 s (sha256 reads about 0.5 GB/s on one core)."""
    shards = getattr(dataset, "shards", None)
    if shards is None:
        return   # an in-memory set (a test's): no shards to check
    from tqdm.auto import tqdm

    from interfuser_lite.data.format import check_shard

    for entry in tqdm(shards, desc=f"checking the {name} shards", unit="shard", delay=3.0, dynamic_ncols=True):
        try:
            check_shard(dataset.root, entry, dataset.manifest)
        except (ValueError, FileNotFoundError) as err:
            raise type(err)(f"{name} {dataset.root}: {err}") from None
