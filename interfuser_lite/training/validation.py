"""Validation metrics of a model on a labelled data set: the numbers in a run's metrics.json.

docs/DESIGN.md sections 5 (training) and 6 (decoding). Downstream of `decode` (the
detections are decoded from the predicted density map as the agent decodes them) and of
`labels` (the ground-truth objects); the trainer imports this module, the driving side
never does. Not to be confused with `world/metrics.py`, the closed-loop driving scores
(DS, RC, IS).

Validation metrics, the ones a driving researcher reads:
- waypoint_l1_m: mean over waypoints of |dx| + |dy| [m] (the L1 distance of each point);
  waypoint_mae_m (per coordinate, the reference's nn.L1Loss) and waypoint_ade_m (L2);
- detection precision / recall / F1: objects decoded from the predicted density map with
  the paper's two-threshold rule (`decode.decode_density`: prob > 0.9, or a 3x3 local
  maximum over all 8 neighbours and > 0.5) matched one-to-one, greedily by distance, to
  the ground-truth objects within 1.5 m; ground-truth objects are the distinct actor
  centres (cell centre + offset) of the positive cells of the target map. The paper's
  rule fires criterion 1 in every cell with prob > 0.9, so one object can give two
  detections (the second counts as a false positive): decoded from the ground-truth map
  itself, the rule scores precision 0.73, recall 0.97, F1 0.83 on minitown. The
  `detection_*_merged` metrics also merge detections within 1 m (`decode_density(...,
  merge_m=1.0)`): the ground truth then scores F1 0.98;
- detection_recall_{vehicle,bicycle,pedestrian}: the merged recall per kind of ground-truth
  object (kind from its extents, `decode.classify`), since the pooled F1 is mostly cars;
- accuracy of light (not green), stop sign and junction (logit > 0 vs label), and the
  balanced accuracy (rare labels: "always no" scores the negative rate) with the label rate.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
from tqdm.auto import tqdm

from interfuser_lite.decode import KIND_NAMES, MERGE_RADIUS_M, classify, decode_density
from interfuser_lite.labels import SAME_OBJECT_M, denormalize_density, density_objects
from interfuser_lite.model import INPUT_KEYS
from interfuser_lite.training.losses import TARGET_KEYS, total_loss

MATCH_RADIUS_M = 1.5  # a detection matches a ground-truth object within this distance


def to_device(batch: dict, device: torch.device) -> dict:
    """The tensors of a batch on `device` (other entries, e.g. strings, dropped)."""
    return {k: v.to(device, non_blocking=True) for k, v in batch.items() if torch.is_tensor(v)}


def target_objects(density_si: np.ndarray, tol_m: float = SAME_OBJECT_M) -> np.ndarray:
    """Ground-truth object centres (M, 2) [m] ego frame of a target map (20, 20, 7) in SI units
    (`labels.density_objects`: cells of one actor store the same centre)."""
    return target_objects_and_kinds(density_si, tol_m)[0]


def target_objects_and_kinds(density_si: np.ndarray, tol_m: float = SAME_OBJECT_M) -> tuple[np.ndarray, np.ndarray]:
    """`target_objects` and each object's kind (M,) from its extents (`decode.classify`)."""
    objects = density_objects(density_si, tol_m=tol_m)
    xy = np.array([[o["x"], o["y"]] for o in objects], dtype=np.float64).reshape(-1, 2)
    kinds = classify(np.array([o["half_length"] for o in objects]), np.array([o["half_width"] for o in objects]))
    return xy, kinds


def matched_truth(pred_xy: np.ndarray, true_xy: np.ndarray, radius_m: float = MATCH_RADIUS_M) -> np.ndarray:
    """(M,) bool: which ground-truth objects a one-to-one matching within radius_m (greedily,
    closest pair first) pairs with a detection."""
    hit = np.zeros(len(true_xy), dtype=bool)
    if len(pred_xy) == 0 or len(true_xy) == 0:
        return hit
    dist = np.linalg.norm(pred_xy[:, None, :] - true_xy[None, :, :], axis=-1)  # (N, M)
    used_p = set()
    for flat in np.argsort(dist, axis=None, kind="stable"):
        i, j = divmod(int(flat), dist.shape[1])
        if dist[i, j] > radius_m:
            break
        if i not in used_p and not hit[j]:
            used_p.add(i)
            hit[j] = True
    return hit


def match_count(pred_xy: np.ndarray, true_xy: np.ndarray, radius_m: float = MATCH_RADIUS_M) -> int:
    """Number of one-to-one matches within radius_m, greedily closest pair first."""
    return int(matched_truth(pred_xy, true_xy, radius_m).sum())


@torch.no_grad()
def validation_metrics(model: nn.Module, loader, device: torch.device, progress: bool = True) -> dict[str, float]:
    """Validation loss parts and driving metrics (module docstring) over a whole loader."""
    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    n = 0
    tp = n_pred = n_true = 0
    tp_merged = n_pred_merged = 0
    kind_hits, kind_counts = np.zeros(len(KIND_NAMES)), np.zeros(len(KIND_NAMES))
    traffic_correct = np.zeros(3)
    traffic_tp, traffic_pos, traffic_tn = np.zeros(3), np.zeros(3), np.zeros(3)
    for batch in tqdm(loader, desc="validate", leave=False, disable=not progress):
        batch = to_device(batch, device)
        pred = model({k: batch[k] for k in INPUT_KEYS if k in batch})
        _, parts = total_loss(pred, {k: batch[k] for k in TARGET_KEYS})
        B = batch["waypoints"].shape[0]
        err = (pred["waypoints"] - batch["waypoints"]).abs()  # (B, L, 2) [m]
        parts["waypoint_l1_m"] = float(err.sum(-1).mean())
        parts["waypoint_mae_m"] = float(err.mean())
        parts["waypoint_ade_m"] = float((pred["waypoints"] - batch["waypoints"]).norm(dim=-1).mean())
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + v * B
        n += B
        said = (pred["traffic"] > 0).cpu().numpy()
        truth_tf = batch["traffic"].cpu().numpy() > 0.5
        traffic_correct += (said == truth_tf).sum(0)
        traffic_tp += (said & truth_tf).sum(0)
        traffic_tn += (~said & ~truth_tf).sum(0)
        traffic_pos += truth_tf.sum(0)
        pred_si = denormalize_density(pred["density"].float()).cpu().numpy()
        true_si = denormalize_density(batch["density"].float()).cpu().numpy()
        for b in range(B):
            det = decode_density(pred_si[b])
            truth, kinds = target_objects_and_kinds(true_si[b])
            tp += match_count(det.xy, truth)
            n_pred += len(det)
            n_true += len(truth)
            merged = decode_density(pred_si[b], merge_m=MERGE_RADIUS_M)
            hit = matched_truth(merged.xy, truth)
            tp_merged += int(hit.sum())
            n_pred_merged += len(merged)
            np.add.at(kind_hits, kinds, hit)
            np.add.at(kind_counts, kinds, 1)
    model.train(was_training)
    if n == 0:
        raise ValueError("the validation set is empty")
    metrics = {k: v / n for k, v in sums.items()}
    precision = tp / n_pred if n_pred else 0.0
    recall = tp / n_true if n_true else 0.0
    precision_m = tp_merged / n_pred_merged if n_pred_merged else 0.0
    recall_m = tp_merged / n_true if n_true else 0.0
    metrics.update(
        detection_precision_merged=precision_m,
        detection_recall_merged=recall_m,
        detection_f1_merged=2 * precision_m * recall_m / (precision_m + recall_m) if precision_m + recall_m else 0.0,
        detection_precision=precision,
        detection_recall=recall,
        detection_f1=2 * precision * recall / (precision + recall) if precision + recall else 0.0,
        detections=n_pred,
        objects=n_true,
        frames=n,
    )
    for k, name in enumerate(KIND_NAMES):
        metrics[f"detection_recall_{name}"] = kind_hits[k] / kind_counts[k] if kind_counts[k] else float("nan")
        metrics[f"objects_{name}"] = kind_counts[k]
    # Accuracy, and balanced accuracy (mean of the recall on positives and on negatives):
    # stop signs and junctions are rare, so "always no" already scores a high accuracy.
    for k, name in enumerate(("light", "stop", "junction")):
        recall_pos = traffic_tp[k] / traffic_pos[k] if traffic_pos[k] else float("nan")
        recall_neg = traffic_tn[k] / (n - traffic_pos[k]) if n - traffic_pos[k] else float("nan")
        metrics[f"{name}_accuracy"] = traffic_correct[k] / n
        metrics[f"{name}_balanced_accuracy"] = 0.5 * (recall_pos + recall_neg)
        metrics[f"{name}_positive_rate"] = traffic_pos[k] / n
    return {k: float(v) for k, v in metrics.items()}
