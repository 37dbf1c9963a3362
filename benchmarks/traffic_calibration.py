"""Diagnosis of the traffic outputs (light not green, stop sign, junction): ranking or threshold?

The validation metric is the balanced accuracy of "logit > 0" (probability 0.5, the agent's
rule). A low figure has two causes that need different remedies: the model cannot tell the
frames apart (a low ROC AUC: it does not see the light or the sign), or it ranks them well but
its logits have moved (a high AUC, but positives below 0 - a calibration shift, e.g. in a
weather darker than any it was trained in). This prints, per output, the AUC and the balanced
accuracy at logit 0, both for the whole set and per weather, and the best balanced accuracy any
threshold would reach on this set with that threshold (chosen on the set itself: a diagnosis,
not a setting).

Usage:
  python benchmarks/traffic_calibration.py [--checkpoint PATH] [--val datasets/minitown-val] [--threads 2]

Prints one JSON object; --out FILE also writes it there.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from interfuser_lite import atomic
from interfuser_lite.data import MinitownDataset
from interfuser_lite.model import INPUT_KEYS, load_pretrained

OUTPUTS = ("light", "stop", "junction")  # the traffic head's three logits, in order
DEFAULT_VAL = Path(__file__).resolve().parents[1] / "datasets" / "minitown-val"   # made by `make data`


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
    model = load_pretrained(checkpoint).eval()
    data = MinitownDataset(root, split="val")
    weather = np.array([data.shards[data.locate(i)[0]]["weather"] for i in range(len(data))])
    logits, truth = [], []
    with torch.no_grad():
        for batch in DataLoader(data, batch_size=batch_size):
            logits.append(model({k: batch[k] for k in INPUT_KEYS if k in batch})["traffic"].numpy())
            truth.append(batch["traffic"].numpy() > 0.5)
    return {"logits": np.concatenate(logits), "truth": np.concatenate(truth), "weather": weather}


def calibration(logits: np.ndarray, truth: np.ndarray, weather: np.ndarray) -> dict:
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default=None, help="a checkpoint (default: the shipped one)")
    parser.add_argument("--val", default=None, help="a data set (default: datasets/minitown-val, `make data`'s "
                        "validation set; without it the benchmark is skipped)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.val is None:   # `make benchmarks` on a fresh clone: say what is missing, fail nothing
        if not (DEFAULT_VAL / "manifest.json").is_file():
            print(f"skipped: needs the data set {DEFAULT_VAL} (make it with `make data`, or pass --val DIR)")
            return
        args.val = str(DEFAULT_VAL)
    torch.set_num_threads(args.threads)
    arrays = traffic_logits(args.checkpoint, args.val)
    result = {"checkpoint": args.checkpoint or "datasets/pretrained/interfuser_lite.pt", "val": args.val,
              "frames": len(arrays["weather"]), **calibration(arrays["logits"], arrays["truth"], arrays["weather"])}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic.write_text(Path(args.out), text + "\n")


if __name__ == "__main__":
    main()
