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

The logic: `interfuser_lite.training.diagnosis`.
Prints one JSON object: per kind its share of the frames, its mean L1 and its share of the total
L1; --out FILE also writes it there.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from interfuser_lite import atomic
from interfuser_lite.training.diagnosis import frame_kinds, per_frame_l1, waypoint_split

DEFAULT_VAL = Path(__file__).resolve().parents[1] / "datasets" / "minitown-val"   # made by `make data`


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
              **waypoint_split(frames["l1"], frame_kinds(frames["waypoints"], frames["goal"]))}
    text = json.dumps(result, indent=1)
    if args.out:
        atomic.write_text(Path(args.out), text + "\n")
    print(text)
    return result


if __name__ == "__main__":
    main()
