"""Checkpoint files: read one safely, rebuild the model it holds (docs/DESIGN.md section 5).

A checkpoint is a `torch.save` dict with at least `config` (a `ModelConfig.to_dict()`) and
`model` (the state dict); a trainer's `last.pt` / `best.pt` add the optimizer and loop
state, `model.pt` and the committed `datasets/pretrained/interfuser_lite.pt` add the
validation `metrics`. Reading uses `weights_only=True` (no code runs) and every failure is
one line naming the file, what is wrong and the command that makes a good one.

Here, not in the trainer, so that whoever drives with a model (`agent.py`, `evaluate.py`,
the lessons) never imports the training loop.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch

from .config import ModelConfig
from .interfuser import InterFuserLite

REPO_ROOT = Path(__file__).resolve().parents[2]
PRETRAINED_PATH = REPO_ROOT / "datasets" / "pretrained" / "interfuser_lite.pt"
PRETRAINED_COMMAND = (
    "python -m interfuser_lite train --data datasets/minitown --val datasets/minitown-val "
    "--preset lite --out runs/lite  (then copy runs/lite/model.pt to {path}; see "
    "datasets/pretrained/README.md)"
)
CHECKPOINT_FORMAT = "interfuser_lite/checkpoint-v1"


def _checkpoint_fix(path: Path) -> str:
    """The command that gives a good checkpoint at `path`."""
    if path.resolve() == PRETRAINED_PATH.resolve():
        return f"restore the committed file with `git checkout -- {PRETRAINED_PATH.relative_to(REPO_ROOT)}`"
    return "make a good one with: " + PRETRAINED_COMMAND.format(path=path)


def _pickle_imports_code(path: Path) -> bool:
    """True when the file is a well-formed plain pickle that imports a global (a class or a
    function): read with pickletools, which parses opcodes and runs nothing."""
    import pickletools

    try:
        with open(path, "rb") as f:
            return any(op.name in ("GLOBAL", "STACK_GLOBAL", "INST", "OBJ") for op, _arg, _pos in pickletools.genops(f))
    except Exception:   # not a pickle at all: any parse error means "no"
        return False


def read_checkpoint(path: Path, map_location: str = "cpu") -> dict:
    """The checkpoint dict at `path`, read with weights_only=True, or an error naming the file,
    what is wrong with it (missing, empty, truncated or not a checkpoint, refused objects, another
    format) and the command that makes a good one. Never suggests weights_only=False."""
    import pickle
    import zipfile

    fix = _checkpoint_fix(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}; {fix}")
    if path.stat().st_size == 0:
        raise ValueError(f"{path} is empty (0 bytes: an interrupted copy or download?); {fix}")
    refused = (f"{path} holds objects that are refused: besides tensors and plain data it asks to import "
               "or call code, which loading could run. It was not loaded (and should not be, unless you know "
               f"who made it and why); {fix}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # torch's note on pickle protocols: the error below says it all
            ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        if "global" in str(err).lower() or (not zipfile.is_zipfile(path) and _pickle_imports_code(path)):
            raise ValueError(refused) from None
        raise ValueError(f"{path} is not a PyTorch checkpoint, or is truncated (it cannot be unpickled); "
                         f"{fix}") from None
    except (RuntimeError, EOFError, IndexError, zipfile.BadZipFile, OSError, ValueError, KeyError) as err:
        raise ValueError(f"{path} is not a PyTorch checkpoint, or is truncated "
                         f"({type(err).__name__}: {str(err).splitlines()[0][:160] if str(err) else ''}); "
                         f"{fix}") from None
    if not isinstance(ckpt, dict) or "config" not in ckpt or "model" not in ckpt:
        raise ValueError(f"{path} is not an interfuser_lite checkpoint (needs 'config' and 'model' entries, "
                         f"found {sorted(ckpt) if isinstance(ckpt, dict) else type(ckpt).__name__}); {fix}")
    if ckpt.get("format", CHECKPOINT_FORMAT) != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} has checkpoint format {ckpt.get('format')!r}; this version reads "
                         f"{CHECKPOINT_FORMAT!r}; {fix}")
    return ckpt


def load_checkpoint(path: str | os.PathLike | None = None, map_location: str = "cpu") -> InterFuserLite:
    """Load an InterFuserLite checkpoint (default: datasets/pretrained/interfuser_lite.pt), in eval mode.

    Accepts the committed pretrained file or any run's model.pt / best.pt / last.pt; reads
    with weights_only=True, rebuilds the model from the stored config (which must be a
    valid ModelConfig) and loads the weights strictly (every key and shape must match).
    """
    path = Path(path) if path is not None else PRETRAINED_PATH
    ckpt = read_checkpoint(path, map_location)
    fix = _checkpoint_fix(path)
    try:
        cfg = ModelConfig.from_dict(ckpt["config"])
    except (ValueError, TypeError) as err:
        raise ValueError(f"{path} was made by another version of interfuser_lite (its model config does not "
                         f"fit this one: {err}); {fix}") from None
    model = InterFuserLite(cfg)
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in ckpt["model"].items()}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise ValueError(f"{path}: weights do not match its stored ModelConfig: {err}; {fix}") from None
    model.metrics = ckpt.get("metrics")  # validation metrics stored with the pretrained file
    return model.eval()
