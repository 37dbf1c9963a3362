"""Atomic file writes: write a temporary file beside the target, then `os.replace` it.

A reader (another process, a resumed run, a crash) then sees the old file or the new one,
never half of one (docs/ARCHITECTURE.md, conventions). Every function takes the target
path first. Dependency-free: the standard library only (`save_torch` imports torch when
called).

The temporary file is `<name>.tmp` beside the target, so a folder's leftovers of a killed
run are found with `glob("*.tmp")`; writers that pick the format from the file's suffix
(PIL's GIF writer) ask for `keep_suffix=True`, which names it `<stem>.tmp<suffix>`.
"""
from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TMP_SUFFIX = ".tmp"


def temp_path(path: str | Path, keep_suffix: bool = False) -> Path:
    """The temporary file written before `path` is replaced: `<name>.tmp` (or `<stem>.tmp<suffix>`)."""
    path = Path(path)
    if keep_suffix:
        return path.with_name(path.stem + TMP_SUFFIX + path.suffix)
    return path.with_name(path.name + TMP_SUFFIX)


@contextmanager
def atomic_path(path: str | Path, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces `path`, on an error it is removed.

        with atomic_path(out / "figure.png") as tmp:
            fig.savefig(tmp, format="png")
    """
    path = Path(path)
    tmp = temp_path(path, keep_suffix)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write `text` to `path` atomically; returns `path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` atomically; returns `path`."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def copy_file(path: str | Path, src: str | Path) -> Path:
    """Copy `src` to `path` atomically (the target first, as everywhere here); returns `path`."""
    with atomic_path(path) as tmp:
        shutil.copyfile(src, tmp)
    return Path(path)


def save_torch(path: str | Path, obj) -> Path:
    """`torch.save(obj)` to `path` atomically (a crash never leaves a half-written checkpoint)."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


LOCK_FILE = ".interfuser.lock"


class FolderBusy(ValueError):
    """Another process of this project is writing the folder (the message names it and its pid)."""


@contextmanager
def folder_lock(folder: str | Path, command: str) -> Iterator[Path]:
    """Hold the one lock every writer of `folder` takes (generate, sample, train, reproduce).

    An exclusive `flock` on `folder/.interfuser.lock`, released by the OS if the process
    dies, so a killed run never leaves the folder locked. A second writer fails at once
    with FolderBusy naming the command and pid that hold it. `folder` must exist.
    """
    import fcntl

    path = Path(folder) / LOCK_FILE
    while True:
        f = open(path, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another command"
            f.close()
            raise FolderBusy(f"{holder} is writing to {folder}; wait for it to finish or stop it, "
                             f"then run again") from None
        # The holder before us may have removed the file between our open and our lock:
        # then we hold a lock on a name nobody else sees, so start again on the new file.
        try:
            same = os.fstat(f.fileno()).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        f.close()
    f.seek(0)
    f.truncate()
    f.write(f"`{command}` (pid {os.getpid()})")
    f.flush()
    try:
        yield path
    finally:
        path.unlink(missing_ok=True)
        f.close()
