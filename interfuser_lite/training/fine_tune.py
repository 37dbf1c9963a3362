"""Starting from a trained checkpoint (not in the paper): --init-from loads its weights (the goal
input may change), --init-partial loads those the model has (an ablation variant of the
checkpoint's model: `interfuser_lite reproduce`'s fine-tuned protocol), --train-only trains some
top-level modules and keeps the rest exactly as the checkpoint had them, BatchNorm statistics
and dropout included."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn as nn

from interfuser_lite.model import InterFuserLite
from interfuser_lite.model.checkpoint import load_checkpoint, read_checkpoint
from interfuser_lite.training.config import TrainConfig


@dataclass(frozen=True)
class PartialInit:
    """What `init_partial` did, by state-dict name (parameters and persistent buffers alike)."""

    loaded: tuple[str, ...]            # the checkpoint's tensor: the same name and shape in the model
    kept_initialised: tuple[str, ...]  # the model's own initialisation: not in the checkpoint, or another shape
    dropped: tuple[str, ...]           # in the checkpoint only: a module the variant removes

    def summary(self) -> dict:
        """JSON-ready: how many tensors were loaded, the names kept at initialisation, the dropped
        tensors' top-level modules (a removed backbone is dozens of names)."""
        return {"loaded": len(self.loaded), "kept_initialised": list(self.kept_initialised),
                "dropped": len(self.dropped), "dropped_modules": sorted({n.split(".", 1)[0] for n in self.dropped})}

    def line(self) -> str:
        """One log line: the counts, with the names kept at initialisation and the dropped modules."""
        kept = f" ({', '.join(self.kept_initialised)})" if self.kept_initialised else ""
        dropped = f" ({', '.join(self.summary()['dropped_modules'])})" if self.dropped else ""
        return (f"{len(self.loaded)} tensors loaded, {len(self.kept_initialised)} kept at initialisation{kept}, "
                f"{len(self.dropped)} dropped{dropped}")


def init_partial(model: nn.Module, checkpoint: str | os.PathLike, map_location: str = "cpu") -> PartialInit:
    """Load into `model` every tensor of `checkpoint`'s state dict that it has with the same name and
    shape; a tensor whose shape the model changes keeps the model's initialisation, one it lacks is
    dropped. For an ablation variant of the checkpoint's model (a sensor removed, the views
    concatenated, no embeddings) whatever the variant shares starts trained. A checkpoint that fills
    less than half of the model's weights (another preset or size) is refused: the run would
    quietly train mostly from scratch."""
    path = Path(checkpoint)
    state = read_checkpoint(path, map_location)["model"]
    own = model.state_dict()
    loaded = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    total = sum(v.numel() for v in own.values())
    share = sum(own[k].numel() for k in loaded) / max(1, total)
    if share < 0.5:
        raise ValueError(f"--init-partial: {path} fills only {share:.0%} of this model's weights (name and shape): "
                         "it was trained with another --preset or model size; start from a checkpoint of the same "
                         "preset")
    model.load_state_dict(loaded, strict=False)   # the rest keep their initialisation: load_state_dict copies
    return PartialInit(loaded=tuple(k for k in own if k in loaded),
                       kept_initialised=tuple(k for k in own if k not in loaded),
                       dropped=tuple(k for k in state if k not in own))


def init_weights(model: InterFuserLite, cfg: TrainConfig, device: torch.device) -> None:
    """--init-from: the checkpoint's weights; its config may differ from the run's only in the goal input
    (goal_lookahead_m, and goal_points 1 -> 2: the goal embedding gains zero columns for the goal after
    the target, so the run starts from the checkpoint's outputs exactly)."""
    init = load_checkpoint(cfg.init_from, map_location=str(device))
    # the goal rule changes what the goal input means, not a weight: fine-tuning may change it
    goal_input = dict(goal_lookahead_m=model.cfg.goal_lookahead_m, goal_points=model.cfg.goal_points)
    if init.cfg.replace(**goal_input) != model.cfg or init.cfg.goal_points > model.cfg.goal_points:
        raise ValueError(f"--init-from: {cfg.init_from} has another model config than --preset "
                         f"{cfg.preset} with these ablation flags (or more goal points: {init.cfg.goal_points}); "
                         "use a matching checkpoint")
    state = init.state_dict()
    key = "waypoint_head.goal_embedding.weight"
    extra = model.state_dict()[key].shape[1] - state[key].shape[1]
    if extra:   # goal_points 1 -> 2
        state[key] = torch.cat([state[key], state[key].new_zeros(state[key].shape[0], extra)], dim=1)
    model.load_state_dict(state)


def trained_modules(model: InterFuserLite, cfg: TrainConfig) -> list[str] | None:
    """The top-level modules --train-only names (None: the whole model trains), checked against the model's."""
    if not cfg.train_only:
        return None
    names = [n.strip() for n in cfg.train_only.split(",") if n.strip()]
    known = [n for n, _ in model.named_children()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ValueError(f"--train-only {cfg.train_only!r}: {unknown or 'no module'} is not a module of the model; "
                         f"name some of {known}")
    if not (cfg.init_from or cfg.init_partial or cfg.resume):
        raise ValueError("--train-only trains part of a model and keeps the rest as it is: start it from a "
                         "trained checkpoint with --init-from (or --init-partial)")
    return names


def freeze_all_but(model: InterFuserLite, cfg: TrainConfig) -> None:
    """--train-only: every parameter outside the named modules stops requiring gradients (so no optimizer
    group holds it and no backward pass reaches it)."""
    names = trained_modules(model, cfg)
    if names is not None:
        for name, p in model.named_parameters():
            p.requires_grad_(name.split(".", 1)[0] in names)


def keep_frozen_in_eval(model: nn.Module) -> None:
    """After model.train(): the modules --train-only froze (parameters, none requiring grad) back in eval
    mode, so their BatchNorm running statistics stay the checkpoint's and no dropout perturbs the
    features the trained part reads. Derived from the parameters, so a resumed run needs no flag parsing."""
    for module in model.children():
        params = list(module.parameters())
        if params and not any(p.requires_grad for p in params):
            module.eval()
