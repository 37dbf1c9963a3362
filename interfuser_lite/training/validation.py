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

from interfuser_lite.driving.decode import KIND_NAMES, MERGE_RADIUS_M, classify, decode_density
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


def _f1(precision: float, recall: float) -> float:
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


class DetectionCounts:
    """Running detection counts over a validation pass: the paper's decode matched to the ground
    truth, the merged decode (`MERGE_RADIUS_M`), and the merged hits per kind of true object."""

    def __init__(self) -> None:
        self.tp = self.n_pred = self.n_true = 0
        self.tp_merged = self.n_pred_merged = 0
        self.kind_hits, self.kind_counts = np.zeros(len(KIND_NAMES)), np.zeros(len(KIND_NAMES))

    def add(self, pred_si: np.ndarray, true_si: np.ndarray) -> None:
        """pred_si, true_si: (B, 20, 20, 7) density maps in SI units (`labels.denormalize_density`)."""
        for b in range(len(pred_si)):
            det = decode_density(pred_si[b])
            truth, kinds = target_objects_and_kinds(true_si[b])
            self.tp += match_count(det.xy, truth)
            self.n_pred += len(det)
            self.n_true += len(truth)
            merged = decode_density(pred_si[b], merge_m=MERGE_RADIUS_M)
            hit = matched_truth(merged.xy, truth)
            self.tp_merged += int(hit.sum())
            self.n_pred_merged += len(merged)
            np.add.at(self.kind_hits, kinds, hit)
            np.add.at(self.kind_counts, kinds, 1)

    def totals(self) -> dict[str, float]:
        """Precision, recall and F1, merged and not, and the detection and object counts."""
        precision = self.tp / self.n_pred if self.n_pred else 0.0
        recall = self.tp / self.n_true if self.n_true else 0.0
        precision_m = self.tp_merged / self.n_pred_merged if self.n_pred_merged else 0.0
        recall_m = self.tp_merged / self.n_true if self.n_true else 0.0
        return dict(
            detection_precision_merged=precision_m,
            detection_recall_merged=recall_m,
            detection_f1_merged=_f1(precision_m, recall_m),
            detection_precision=precision,
            detection_recall=recall,
            detection_f1=_f1(precision, recall),
            detections=self.n_pred,
            objects=self.n_true,
        )

    def per_kind(self) -> dict[str, float]:
        """The merged recall and the object count per kind (NaN recall for a kind with no object)."""
        out = {}
        for k, name in enumerate(KIND_NAMES):
            count = self.kind_counts[k]
            out[f"detection_recall_{name}"] = self.kind_hits[k] / count if count else float("nan")
            out[f"objects_{name}"] = self.kind_counts[k]
        return out


class TrafficCounts:
    """Running counts of the traffic outputs (light not green, stop sign, junction; logit > 0 vs label)."""

    def __init__(self) -> None:
        self.correct, self.tp, self.pos, self.tn = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)

    def add(self, said: np.ndarray, truth: np.ndarray) -> None:
        """said, truth: (B, 3) bool."""
        self.correct += (said == truth).sum(0)
        self.tp += (said & truth).sum(0)
        self.tn += (~said & ~truth).sum(0)
        self.pos += truth.sum(0)

    def metrics(self, n: int) -> dict[str, float]:
        """Accuracy, and balanced accuracy (mean of the recall on positives and on negatives: stop signs
        and junctions are rare, so "always no" already scores a high accuracy), and the label rate."""
        out = {}
        for k, name in enumerate(("light", "stop", "junction")):
            recall_pos = self.tp[k] / self.pos[k] if self.pos[k] else float("nan")
            recall_neg = self.tn[k] / (n - self.pos[k]) if n - self.pos[k] else float("nan")
            out[f"{name}_accuracy"] = self.correct[k] / n
            out[f"{name}_balanced_accuracy"] = 0.5 * (recall_pos + recall_neg)
            out[f"{name}_positive_rate"] = self.pos[k] / n
        return out


@torch.no_grad()
def validation_metrics(model: nn.Module, loader, device: torch.device, progress: bool = True) -> dict[str, float]:
    """Validation loss parts and driving metrics (module docstring) over a whole loader."""
    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    n = 0
    detection, traffic = DetectionCounts(), TrafficCounts()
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
        traffic.add((pred["traffic"] > 0).cpu().numpy(), batch["traffic"].cpu().numpy() > 0.5)
        detection.add(denormalize_density(pred["density"].float()).cpu().numpy(),
                      denormalize_density(batch["density"].float()).cpu().numpy())
    model.train(was_training)
    if n == 0:
        raise ValueError("the validation set is empty")
    metrics = {k: v / n for k, v in sums.items()}
    metrics.update(detection.totals(), frames=n)
    metrics.update(detection.per_kind())
    metrics.update(traffic.metrics(n))
    return {k: float(v) for k, v in metrics.items()}
