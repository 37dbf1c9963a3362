"""`python -m interfuser_lite generate` and `sample` (the data card: datasets/README.md)."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from interfuser_lite import fast_mode
from interfuser_lite.data.config import SAMPLE_FRAMES, GenerateConfig
from interfuser_lite.data.generation import generate, make_sample
from interfuser_lite.preprocess import PRESETS
from interfuser_lite.world.expert import NOISE_MODES
from interfuser_lite.world.weather import WEATHER_SPLITS, WEATHERS


def parse_towns(text: str) -> list[str]:
    from interfuser_lite.world.towns import TOWNS

    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in TOWNS]
    if bad or not names:
        raise ValueError(f"unknown town(s) {bad or text!r}; choose from {', '.join(TOWNS)}")
    return names


def parse_weathers(text: str) -> list[str]:
    """'train' / 'test' (the held-out presets) / 'all', or a comma list of preset names."""
    if text in WEATHER_SPLITS:
        return list(WEATHER_SPLITS[text])
    if text == "all":
        return list(WEATHERS)
    names = [w.strip() for w in text.split(",") if w.strip()]
    bad = [w for w in names if w not in WEATHERS]
    if bad or not names:
        raise ValueError(f"unknown weather(s) {bad or text!r}; choose train, test, all or from {', '.join(WEATHERS)}")
    return names


def _cmd_generate(args: argparse.Namespace) -> int:
    cfg = GenerateConfig(towns=parse_towns(args.towns), weathers=parse_weathers(args.weathers),
                         frames=args.frames, seed=args.seed, raw=args.raw, preset=args.preset,
                         recovery_noise_hz=args.recovery_noise_hz, recovery_noise_mode=args.recovery_noise_mode,
                         goal_lookahead_m=args.goal_lookahead_m)
    if fast_mode():
        cfg.frames = min(cfg.frames, 40)
    stats: dict = {}
    t0 = time.perf_counter()
    m = generate(cfg, args.out, workers=args.workers, resume=args.resume, stats=stats)
    dt = time.perf_counter() - t0
    new = stats["frames_generated"]
    print(json.dumps({"out": str(args.out), "frames": m["total_frames"], "frames_generated_now": new,
                      "shards": len(m["shards"]), "seconds": round(dt, 1),
                      "frames_per_s": round(new / max(dt, 1e-9), 2)}))
    return 0


def _cmd_sample(args: argparse.Namespace) -> int:
    out = Path(args.out)
    m = make_sample(out, workers=args.workers)
    size = sum((out / s["file"]).stat().st_size for s in m["shards"])
    print(json.dumps({"out": str(out), "frames": m["total_frames"], "megabytes": round(size / 1e6, 2)}))
    return 0


def add_commands(subparsers) -> None:
    """Register `generate` and `sample` on the CLI (see interfuser_lite/__main__.py)."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    g = subparsers.add_parser("generate", help="drive the expert and write a data set of shards", formatter_class=fmt,
                              description="Drive the expert over the towns' routes and save every 10th step "
                              "(2 Hz) as shards plus manifest.json (datasets/README.md is the data card). "
                              "--out must be a new or empty folder, or this data set with --resume: nothing "
                              "else in a folder is overwritten or removed, and a killed run continues with "
                              "the same command and --resume. "
                              "Example: python -m interfuser_lite generate --towns town01,town02 --frames 2000 "
                              "--out datasets/small --workers 2")
    g.add_argument("--towns", default="town01,town02,town03,town04", help="comma list of towns")
    g.add_argument("--weathers", default="train", help="train, test, all, or a comma list of presets")
    g.add_argument("--frames", type=int, default=20000, help="frames to save (2 Hz)")
    g.add_argument("--out", default="datasets/minitown", help="output folder")
    g.add_argument("--seed", type=int, default=0, help="base seed (chunk k uses SeedSequence([seed, k]))")
    g.add_argument("--workers", type=int, default=2, help="worker processes (does not change the bytes)")
    g.add_argument("--resume", action="store_true", help="continue a killed run in --out")
    g.add_argument("--raw", action="store_true", help="also keep raw camera images and point clouds")
    g.add_argument("--preset", choices=tuple(PRESETS), default="lite",
                   help="input geometry (preprocess.PRESETS): lite renders 400x300 cameras, 112/64 px crops "
                        "and a 112x112 LiDAR grid (114 KB a frame); paper: the paper's 800x600, 224/128 px "
                        "and 224x224 (415 KB a frame), for train --preset paper")
    g.add_argument("--recovery-noise-hz", type=float, default=0.0,
                   help="recovery data: steering perturbations of the expert per second (0: the clean "
                        "expert, as in the paper; the shipped checkpoint's training set uses 0.5)")
    g.add_argument("--recovery-noise-mode", choices=NOISE_MODES, default="offset",
                   help="offset: added to the expert's live steering (drifts up to ~1 m); lapse: the "
                        "steering held, uncorrected, for the perturbation (drifts 2-5 m; world/expert.py)")
    g.add_argument("--goal-lookahead-m", type=float, default=0.0,
                   help="the goal label is the first goal point at least this far away (0: the next goal, "
                        "as in the paper); must match the model's goal_lookahead_m")
    g.set_defaults(func=_cmd_generate)
    s = subparsers.add_parser(
        "sample", help="(re)make the small committed sample (100 frames, raw sensors)", formatter_class=fmt,
        description=f"Make the committed sample the lessons read: {SAMPLE_FRAMES} frames over the four "
        "training towns, with raw camera images and point clouds of one frame in four (6.6 MB; "
        "data.sample_config). Same seed, same frames (byte for byte on the same kind of CPU). A sample of "
        "this code is verified and finished; one "
        "made by an older version of the code is regenerated in place (the files removed are named); any "
        "other data set in --out is refused and left as it is. "
        "Example: python -m interfuser_lite sample --out datasets/sample")
    s.add_argument("--out", default="datasets/sample", help="output folder")
    s.add_argument("--workers", type=int, default=2, help="worker processes (does not change the bytes)")
    s.set_defaults(func=_cmd_sample)
