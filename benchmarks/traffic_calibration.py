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

The logic: `interfuser_lite.training.diagnosis`. Prints one JSON object; --out FILE also writes it there.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from interfuser_lite import atomic
from interfuser_lite.training.diagnosis import traffic_calibration, traffic_logits

DEFAULT_VAL = Path(__file__).resolve().parents[1] / "datasets" / "minitown-val"   # made by `make data`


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
              "frames": len(arrays["weather"]),
              **traffic_calibration(arrays["logits"], arrays["truth"], arrays["weather"])}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic.write_text(Path(args.out), text + "\n")


if __name__ == "__main__":
    main()
