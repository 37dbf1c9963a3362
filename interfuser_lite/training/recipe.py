"""The paper's optimisation (appendix C, table 6): AdamW parameter groups (the CNN backbones at a
fraction of the transformer's learning rate, no decay on biases, norms and embeddings), the
warm-up + cosine schedule, and one clipped optimizer step on the paper's loss."""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from interfuser_lite.model import INPUT_KEYS, InterFuserLite
from interfuser_lite.training.losses import TARGET_KEYS, total_loss
from interfuser_lite.training.state import NonFiniteLoss

WARMUP_FRACTION = 5 / 35  # paper: 5 warm-up epochs of 35
MIN_LR_FRACTION = 0.01  # the cosine decays to 1% of the initial learning rate


def parameter_groups(model: InterFuserLite, lr: float, backbone_lr_ratio: float, weight_decay: float) -> list[dict]:
    """AdamW groups: backbone vs transformer learning rate, x decay vs no decay.

    Weight decay applies to weight matrices and kernels (dim >= 2) but not to biases,
    norm parameters and the 1-D embeddings (the usual AdamW practice, as in nanoGPT).
    """
    groups: dict[tuple[bool, bool], list] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        backbone = name.startswith(("camera_backbone.", "lidar_backbone."))
        decay = p.dim() >= 2 and "embedding" not in name and "query_position" not in name
        groups.setdefault((backbone, decay), []).append(p)
    out = []
    for (backbone, decay), params in sorted(groups.items()):
        base = lr * (backbone_lr_ratio if backbone else 1.0)
        out.append({"params": params, "lr": base, "base_lr": base,
                    "weight_decay": weight_decay if decay else 0.0,
                    "name": ("backbone" if backbone else "transformer") + ("" if decay else "_no_decay")})
    return out


def lr_factor(step: float, total_steps: int, warmup_steps: int) -> float:
    """Learning-rate multiplier at optimizer step `step` (0-based): linear warm-up, then cosine
    down to MIN_LR_FRACTION at `total_steps`. The run's one schedule: a --stop-after-min run asks it
    at the step its clock has reached, `schedule_progress(...) * total_steps` (a float)."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return MIN_LR_FRACTION + (1 - MIN_LR_FRACTION) * 0.5 * (1 + math.cos(math.pi * progress))


def schedule_progress(step: int, total_steps: int, elapsed_s: float, stop_after_s: float | None) -> float:
    """Fraction of the run done: by steps, or by wall time when the run stops after `stop_after_s`
    seconds (--stop-after-min), whichever is further.

    With a stop-after limit the learning rate follows the clock, so the cosine ends on time
    whatever the machine's load - at the price of step-exact reproducibility.
    """
    progress = step / total_steps
    if stop_after_s:
        progress = max(progress, elapsed_s / stop_after_s)
    return min(progress, 1.0)


def train_step(model: nn.Module, batch: dict, optimizer: torch.optim.Optimizer, grad_clip: float,
               traffic_pos_weight: torch.Tensor | None = None, object_power: float = 0.0,
               negative_weight: float = 1.0) -> dict[str, float]:
    """One optimizer step on one batch (already on the device). Returns the loss parts and grad norm."""
    pred = model({k: batch[k] for k in INPUT_KEYS if k in batch})
    loss, parts = total_loss(pred, {k: batch[k] for k in TARGET_KEYS}, traffic_pos_weight, object_power,
                              negative_weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    parts["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip))
    # Checked after backward, not before: under DDP the all-reduce spreads one rank's NaN to every
    # rank's gradient norm, so all ranks stop together. The step is not taken: the weights stay good.
    if not (math.isfinite(parts["total"]) and math.isfinite(parts["grad_norm"])):
        raise NonFiniteLoss(f"the training loss is {parts['total']:.4g} (gradient norm {parts['grad_norm']:.4g})")
    optimizer.step()
    return parts
