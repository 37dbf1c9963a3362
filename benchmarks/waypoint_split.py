"""Where the waypoint L1 comes from: the validation L1 split by the kind of frame.

A junction's entry is a goal point (the leaderboard's downsampling keeps the points where the
road option changes), so while the car approaches a junction the paper's target point is the
stop line, straight ahead, and nothing the paper's model reads says which way the route turns
after it - yet the 20 m of labelled waypoints already do. This splits the L1 (the validation
metric, `training.validation`: mean over waypoints of |dx| + |dy| [m]) over three kinds of frame:

- straight: the last (20 m) waypoint of the label within TURN_M of the heading's line;
- turning, goal shows it: a turning plan, the goal more than GOAL_AHEAD_RAD off the heading;
- turning, goal straight ahead: a turning plan with the goal straight ahead - the frames whose
  turn no input of the paper's model disambiguates (a `goal_points = 2` model also reads the
  goal after it, the junction's exit).

Usage:
  python benchmarks/waypoint_split.py [--checkpoint PATH] [--val datasets/minitown-val] [--threads 2]

Prints one JSON object: per kind its share of the frames, its mean L1 and its share of the total
L1; --out FILE also writes it there.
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

# Looser than the trainer's TURN_LATERAL_M (4 m, training.sampling): this counts gentle turns as turning too.
TURN_M = 2.0             # [m] the 20 m waypoint further aside than this: the plan turns
GOAL_AHEAD_RAD = 0.2     # [rad] (about 11 deg) the goal's bearing within this: straight ahead
KINDS = ("straight", "turning, goal shows it", "turning, goal straight ahead")
DEFAULT_VAL = Path(__file__).resolve().parents[1] / "datasets" / "minitown-val"   # made by `make data`


def frame_kinds(waypoints: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(N,) int, an index into KINDS, from the labels: waypoints (N, L, 2) and goal (N, 2) [m] ego."""
    turning = np.abs(waypoints[:, -1, 1]) > TURN_M
    goal_ahead = np.abs(np.arctan2(goal[:, 1], goal[:, 0])) <= GOAL_AHEAD_RAD
    return np.where(~turning, 0, np.where(goal_ahead, 2, 1))


def per_frame_l1(checkpoint: str | None, root: str, batch_size: int = 50) -> dict[str, np.ndarray]:
    """{"l1": (N,) [m] per frame, "waypoints": (N, L, 2), "goal": (N, 2)} over the whole data set."""
    model = load_pretrained(checkpoint).eval()
    data = MinitownDataset(root, split="val")
    l1, wps, goals = [], [], []
    with torch.no_grad():
        for batch in DataLoader(data, batch_size=batch_size):
            pred = model({k: batch[k] for k in INPUT_KEYS if k in batch})["waypoints"]
            l1.append((pred - batch["waypoints"]).abs().sum(-1).mean(-1).numpy())   # (B,) [m]
            wps.append(batch["waypoints"].numpy())
            goals.append(batch["goal"].numpy())
    return {"l1": np.concatenate(l1), "waypoints": np.concatenate(wps), "goal": np.concatenate(goals)}


def split(l1: np.ndarray, kinds: np.ndarray) -> dict:
    """The summary: overall L1 and, per kind, share of frames, mean L1, share of the total L1."""
    total = float(l1.sum())
    out = {"frames": int(len(l1)), "waypoint_l1_m": float(l1.mean()), "kinds": {}}
    for k, name in enumerate(KINDS):
        sel = kinds == k
        out["kinds"][name] = {"share": float(sel.mean()),
                              "l1_m": float(l1[sel].mean()) if sel.any() else float("nan"),
                              "share_of_l1": float(l1[sel].sum() / total) if total > 0 else float("nan")}
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None, help="default: the shipped datasets/pretrained/interfuser_lite.pt")
    p.add_argument("--val", default=None, help="a generated data set (default: datasets/minitown-val, made by "
                   "make data; without it the benchmark is skipped)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    if args.val is None:   # `make benchmarks` on a fresh clone: say what is missing, fail nothing
        if not (DEFAULT_VAL / "manifest.json").is_file():
            print(f"skipped: needs the data set {DEFAULT_VAL} (make it with `make data`, or pass --val DIR)")
            return {"skipped": str(DEFAULT_VAL)}
        args.val = str(DEFAULT_VAL)
    torch.set_num_threads(args.threads)
    frames = per_frame_l1(args.checkpoint, args.val)
    result = {"checkpoint": args.checkpoint or "shipped", "val": args.val,
              **split(frames["l1"], frame_kinds(frames["waypoints"], frames["goal"]))}
    text = json.dumps(result, indent=1)
    if args.out:
        atomic.write_text(Path(args.out), text + "\n")
    print(text)
    return result


if __name__ == "__main__":
    main()
