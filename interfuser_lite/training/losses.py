"""The training loss of InterFuser, one function per term (paper appendix A).

    L     = 0.4 L_pt + 0.4 L_map + 1.0 L_tf                          (appendix A, table 6)
    L_pt  = sum_l || w_l - w_l^p ||_1 / (2L)   (A.1, as the reference computes it; below)
    L_map = L_prob + L_meta                                           (A.2)
    L_prob = (L_prob^0 + L_prob^1) / 2    mean |error| over negative and over positive cells
    L_meta = 1/C_1 sum_{positive cells} sum_{k=1..6} |M_k - M^_k|
    L_tf  = 0.2 L_light + 0.01 L_stop + 0.1 L_junction, each a binary cross-entropy (A.3)

Batch conventions (the appendix writes every term for one sample):
- L_pt: A.1 is written as a sum over the L waypoints; the reference implementation, with
  which the weights of table 6 were tuned, takes nn.L1Loss, the mean over all 2L numbers,
  1/(2L) = 1/20 of the sum. We use the mean by default: with the sum, L_pt outweighs the
  other terms 20x more and starves them (measured: overfitting one batch of 8 for 300
  steps leaves the light BCE at 0.59 with the sum, 0.005 with the mean).
  `waypoint_loss(..., reduction="sum")` is the formula as printed.
- L_prob and L_meta pool the cells of every map in the batch before dividing by C_0 and
  C_1, so every positive cell weighs the same and a map with no object needs no special
  case (this is what the reference does).
- Object-weighted map loss (`object_power > 0`; not in the paper, 0 by default): a car
  covers about ten cells and a pedestrian one or two, so in the pooled positive means a
  pedestrian weighs a tenth of a car and the model can score well while never finding
  one (measured on v2: recall 0.90 for cars, 0.005 for pedestrians, 0.03 for bicycles).
  With the switch each positive cell weighs 1 / (the cells its object covers, from the
  target's extents) ** object_power: 1 makes every object count the same (object-balanced),
  0.5 lies between that and the paper's pooled mean.
- Negative weight of L_prob (`negative_weight`; not in the paper, 1 by default). An L1 loss
  is minimised by a (weighted) median, not a mean: where a context holds an object with
  chance q, the best output is the positive label when q x (weight of a positive cell) >
  (1 - q) x (weight of a negative cell), and 0 otherwise - a decision, not a probability.
  The balanced means weigh a positive cell about N_neg / N_pos times a negative one (about
  40 on minitown's maps, several hundred for a pedestrian with object_power 1), so the model
  marks an object wherever its chance exceeds a few percent: confident phantoms, which no
  decoding threshold removes. negative_weight k multiplies the negative mean, which moves
  that point to about k times as high a chance.
- Positive cells: the paper's indicator [M^_ij0 = 1] assumes 0/1 labels; our labels are
  soft (docs/DESIGN.md section 3: sqrt(0.5 / max(0.5, d)) on every covered cell, 0 elsewhere), so
  a cell is positive when its target probability is > POSITIVE_THRESHOLD = 0, i.e. when
  an actor covers it, and negative when its target is exactly 0.

Inputs are the model's output dict and a target dict (`interfuser_lite.data` items):
`waypoints` (B, L, 2) [m] ego frame; `density` (B, R, R, 7): channel 0 probability in
[0, 1] (the model's is already through a sigmoid), channels 1-6 normalised meta;
`traffic` (B, 3): the model's logits, the target's {0, 1} labels
[light not green, stop sign ahead, in junction].
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from interfuser_lite.labels import CELL_M, DENSITY_META_SCALE

TARGET_KEYS = ("waypoints", "density", "traffic")   # the target entries total_loss reads

POSITIVE_THRESHOLD = 0.0  # a density cell is positive when its target probability is > this
LAMBDA_PT = 0.4  # waypoint loss weight (paper table 6)
LAMBDA_MAP = 0.4  # density map loss weight
LAMBDA_TF = 1.0  # traffic information loss weight
LAMBDA_LIGHT = 0.2  # traffic light (not green) weight inside L_tf
LAMBDA_STOP = 0.01  # stop sign weight inside L_tf
LAMBDA_JUNCTION = 0.1  # junction weight inside L_tf


def waypoint_loss(pred: torch.Tensor, target: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """L_pt, the L1 error of the waypoints. pred, target: (B, L, 2) [m]. Returns a scalar [m].

    reduction "mean": mean |error| over the B x L x 2 numbers (the reference, the default);
    "sum": sum over the L waypoints of the L1 norm, mean over the batch (A.1 as printed).
    """
    err = (pred - target).abs()  # (B, L, 2)
    if reduction == "mean":
        return err.mean()
    if reduction == "sum":
        return err.sum(dim=(1, 2)).mean()
    raise ValueError(f"reduction must be 'mean' or 'sum', got {reduction!r}")


def positive_cells(target_density: torch.Tensor) -> torch.Tensor:
    """(B, R, R, 7) -> (B, R, R) bool: cells whose target probability is > POSITIVE_THRESHOLD."""
    return target_density[..., 0] > POSITIVE_THRESHOLD


def positive_weights(target_density: torch.Tensor, object_power: float = 0.0) -> torch.Tensor:
    """(B, R, R) weight of each positive cell in the positive means (0 elsewhere): 1 (the paper,
    object_power 0), else 1 / max(1, footprint / cell area) ** object_power, the footprint
    4 x half-length x half-width [m^2] of the cell's object read from the target."""
    if object_power < 0:
        raise ValueError(f"object_power is {object_power}; it must be >= 0 (0: the paper's loss, 1: object-balanced)")
    pos = positive_cells(target_density).to(target_density.dtype)
    if object_power == 0:
        return pos
    scale = torch.as_tensor(DENSITY_META_SCALE, dtype=target_density.dtype, device=target_density.device)
    half_length, half_width = target_density[..., 4] * scale[4], target_density[..., 5] * scale[5]
    cells = (4.0 * half_length * half_width / CELL_M ** 2).clamp(min=1.0)
    return pos / cells ** object_power


def probability_loss(pred_density: torch.Tensor, target_density: torch.Tensor,
                     object_power: float = 0.0, negative_weight: float = 1.0) -> torch.Tensor:
    """L_prob: balanced L1 of channel 0 = (mean over negative cells + mean over positive cells) / 2.

    A mean over an empty set contributes 0 (a batch without objects has no positive term).
    object_power: the positive mean weighted per object; negative_weight: the negative mean
    multiplied by it (module docstring; neither is the paper's).
    """
    if not negative_weight > 0:
        raise ValueError(f"negative_weight is {negative_weight}; it must be > 0 (1: the paper's loss)")
    err = (pred_density[..., 0] - target_density[..., 0]).abs()  # (B, R, R)
    neg = ~positive_cells(target_density)
    w = positive_weights(target_density, object_power)
    loss_neg = err[neg].sum() / neg.sum().clamp(min=1)
    loss_pos = (w * err).sum() / w.sum().clamp(min=1e-6)
    return 0.5 * (negative_weight * loss_neg + loss_pos)


def meta_loss(pred_density: torch.Tensor, target_density: torch.Tensor, object_power: float = 0.0) -> torch.Tensor:
    """L_meta: L1 of channels 1-6, summed over the channels, averaged over positive cells only
    (weighted per object with object_power > 0)."""
    w = positive_weights(target_density, object_power)  # (B, R, R)
    err = (pred_density[..., 1:] - target_density[..., 1:]).abs().sum(dim=-1)  # (B, R, R)
    return (w * err).sum() / w.sum().clamp(min=1e-6)


def density_loss(pred_density: torch.Tensor, target_density: torch.Tensor,
                 object_power: float = 0.0, negative_weight: float = 1.0) -> torch.Tensor:
    """L_map = L_prob + L_meta."""
    return (probability_loss(pred_density, target_density, object_power, negative_weight)
            + meta_loss(pred_density, target_density, object_power))


def traffic_losses(pred_logits: torch.Tensor, target: torch.Tensor,
                   pos_weight: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Binary cross-entropy per traffic output. pred_logits, target: (B, 3). Returns light/stop/junction.

    pos_weight: optional (3,) weight of the positive term per output (not in the paper): with
    the training set's negative/positive ratio, a rare "yes" (a stop sign in 2% of the frames)
    weighs as much as all the "no"s, so the output cannot win by always saying no.
    """
    bce = F.binary_cross_entropy_with_logits(pred_logits, target.float(), reduction="none",
                                             pos_weight=pos_weight).mean(dim=0)  # (3,)
    return {"light": bce[0], "stop": bce[1], "junction": bce[2]}


def traffic_loss(pred_logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L_tf = 0.2 L_light + 0.01 L_stop + 0.1 L_junction."""
    t = traffic_losses(pred_logits, target)
    return LAMBDA_LIGHT * t["light"] + LAMBDA_STOP * t["stop"] + LAMBDA_JUNCTION * t["junction"]


def total_loss(pred: dict, target: dict,
               traffic_pos_weight: torch.Tensor | None = None,
               object_power: float = 0.0, negative_weight: float = 1.0) -> tuple[torch.Tensor, dict[str, float]]:
    """L = 0.4 L_pt + 0.4 L_map + 1.0 L_tf. Returns (loss, parts) with parts as floats for logging.

    parts: total, pt, map, prob, meta, tf, light, stop, junction (unweighted terms).
    traffic_pos_weight: see traffic_losses (None: the paper's plain BCE).
    object_power: see positive_weights (0: the paper's pooled positive means); negative_weight: see
    probability_loss (1: the paper's).
    """
    for key in ("waypoints", "density", "traffic"):
        if key not in pred or key not in target:
            raise ValueError(f"total_loss needs '{key}' in both pred and target; "
                             f"pred has {sorted(pred)}, target has {sorted(target)}")
        if pred[key].shape != target[key].shape:
            raise ValueError(f"'{key}': prediction shape {tuple(pred[key].shape)} "
                             f"!= target shape {tuple(target[key].shape)}")
    l_pt = waypoint_loss(pred["waypoints"], target["waypoints"])
    l_prob = probability_loss(pred["density"], target["density"], object_power, negative_weight)
    l_meta = meta_loss(pred["density"], target["density"], object_power)
    l_map = l_prob + l_meta
    t = traffic_losses(pred["traffic"], target["traffic"], traffic_pos_weight)
    l_tf = LAMBDA_LIGHT * t["light"] + LAMBDA_STOP * t["stop"] + LAMBDA_JUNCTION * t["junction"]
    loss = LAMBDA_PT * l_pt + LAMBDA_MAP * l_map + LAMBDA_TF * l_tf
    parts = {"total": loss, "pt": l_pt, "map": l_map, "prob": l_prob, "meta": l_meta, "tf": l_tf, **t}
    return loss, {k: float(v.detach()) for k, v in parts.items()}
