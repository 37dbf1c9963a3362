"""Where a checkpoint's validation numbers come from (diagnoses, not metrics the trainer logs).

The waypoint L1 split by the kind of frame (`frame_kinds`, `waypoint_split`): a junction's entry
is a goal point, so while the car approaches a junction the paper's target point is the stop
line, straight ahead, and nothing the paper's model reads says which way the route turns after
it - yet the 20 m of labelled waypoints already do. Three kinds: straight (the 20 m waypoint
within TURN_M of the heading's line); turning, the goal showing it (more than GOAL_AHEAD_RAD
off the heading); turning with the goal straight ahead (a `goal_points = 2` model also reads
the goal after it).

The traffic outputs, ranking or threshold (`traffic_calibration`): the validation metric is the
balanced accuracy of "logit > 0". A low figure means the model cannot tell the frames apart (a
low ROC AUC) or ranks them well with shifted logits (a high AUC, positives below 0: a
calibration shift, e.g. in a weather darker than any it was trained in); per output, the AUC,
the balanced accuracy at logit 0, per weather, and the best balanced accuracy any threshold
reaches on the set itself (a diagnosis, not a setting).

`benchmarks/waypoint_split.py` and `benchmarks/traffic_calibration.py` print them as JSON.
"""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader

from interfuser_lite.data import MinitownDataset
from interfuser_lite.model import INPUT_KEYS, load_checkpoint

# Looser than the trainer's TURN_LATERAL_M (4 m, sampling.py): this counts gentle turns as turning too.
TURN_M = 2.0             # [m] the 20 m waypoint further aside than this: the plan turns
GOAL_AHEAD_RAD = 0.2     # [rad] (about 11 deg) the goal's bearing within this: straight ahead
KINDS = ("straight", "turning, goal shows it", "turning, goal straight ahead")
OUTPUTS = ("light", "stop", "junction")  # the traffic head's three logits, in order


def frame_kinds(waypoints: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(N,) int, an index into KINDS, from the labels: waypoints (N, L, 2) and goal (N, 2) [m] ego."""
    turning = np.abs(waypoints[:, -1, 1]) > TURN_M
    goal_ahead = np.abs(np.arctan2(goal[:, 1], goal[:, 0])) <= GOAL_AHEAD_RAD
    return np.where(~turning, 0, np.where(goal_ahead, 2, 1))


def per_frame_l1(checkpoint: str | None, root: str, batch_size: int = 50) -> dict[str, np.ndarray]:
    """{"l1": (N,) [m] per frame, "waypoints": (N, L, 2), "goal": (N, 2)} over the whole data set."""
    model = load_checkpoint(checkpoint).eval()
    data = MinitownDataset(root, split="val")
    l1, wps, goals = [], [], []
    with torch.no_grad():
        for batch in DataLoader(data, batch_size=batch_size):
            pred = model({k: batch[k] for k in INPUT_KEYS if k in batch})["waypoints"]
            l1.append((pred - batch["waypoints"]).abs().sum(-1).mean(-1).numpy())   # (B,) [m]
            wps.append(batch["waypoints"].numpy())
            goals.append(batch["goal"].numpy())
    return {"l1": np.concatenate(l1), "waypoints": np.concatenate(wps), "goal": np.concatenate(goals)}


def waypoint_split(l1: np.ndarray, kinds: np.ndarray) -> dict:
    """The summary: overall L1 and, per kind, share of frames, mean L1, share of the total L1."""
    total = float(l1.sum())
    out = {"frames": int(len(l1)), "waypoint_l1_m": float(l1.mean()), "kinds": {}}
    for k, name in enumerate(KINDS):
        sel = kinds == k
        out["kinds"][name] = {"share": float(sel.mean()),
                              "l1_m": float(l1[sel].mean()) if sel.any() else float("nan"),
                              "share_of_l1": float(l1[sel].sum() / total) if total > 0 else float("nan")}
    return out


def roc_auc(score: np.ndarray, truth: np.ndarray) -> float:
    """Probability that a random positive scores above a random negative (ties count half)."""
    pos, neg = score[truth], score[~truth]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    neg = np.sort(neg)
    below = np.searchsorted(neg, pos, side="left")
    ties = np.searchsorted(neg, pos, side="right") - below
    return float((below + 0.5 * ties).sum() / (len(pos) * len(neg)))


def balanced_accuracy(said: np.ndarray, truth: np.ndarray) -> float:
    """Mean of the recall on positives and on negatives (NaN without one of them)."""
    if truth.all() or not truth.any():
        return float("nan")
    return float(0.5 * ((said & truth).sum() / truth.sum() + (~said & ~truth).sum() / (~truth).sum()))


def traffic_logits(checkpoint: str | None, root: str, batch_size: int = 50) -> dict[str, np.ndarray]:
    """{"logits": (N, 3), "truth": (N, 3) bool, "weather": (N,) str} over the whole data set, in order."""
    model = load_checkpoint(checkpoint).eval()
    data = MinitownDataset(root, split="val")
    weather = np.array([data.shards[data.locate(i)[0]]["weather"] for i in range(len(data))])
    logits, truth = [], []
    with torch.no_grad():
        for batch in DataLoader(data, batch_size=batch_size):
            logits.append(model({k: batch[k] for k in INPUT_KEYS if k in batch})["traffic"].numpy())
            truth.append(batch["traffic"].numpy() > 0.5)
    return {"logits": np.concatenate(logits), "truth": np.concatenate(truth), "weather": weather}


def traffic_calibration(logits: np.ndarray, truth: np.ndarray, weather: np.ndarray) -> dict:
    """Per output: positive rate, AUC, balanced accuracy at logit 0, per weather, and the best threshold."""
    out = {}
    for j, name in enumerate(OUTPUTS):
        s, y = logits[:, j], truth[:, j]
        thresholds = np.unique(np.quantile(s, np.linspace(0.005, 0.995, 199)))
        best_ba, best_t = max(((balanced_accuracy(s > t, y), float(t)) for t in thresholds),
                              key=lambda p: -1.0 if np.isnan(p[0]) else p[0])
        out[name] = {
            "positive_rate": round(float(y.mean()), 4), "auc": round(roc_auc(s, y), 4),
            "balanced_accuracy_at_0": round(balanced_accuracy(s > 0, y), 4),
            "by_weather": {w: {"auc": round(roc_auc(s[weather == w], y[weather == w]), 4),
                               "balanced_accuracy_at_0": round(balanced_accuracy(s[weather == w] > 0,
                                                                                 y[weather == w]), 4),
                               "positive_logit_median": round(float(np.median(s[(weather == w) & y])), 2)
                               if ((weather == w) & y).any() else None}
                           for w in sorted(set(weather.tolist()))},
            "best_balanced_accuracy_on_this_set": round(best_ba, 4), "at_logit": round(best_t, 2),
        }
    return out
