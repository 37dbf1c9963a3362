"""How fast the shipped checkpoint's forward pass can go on one CPU thread, by inference path, and how
far each path's outputs are from the eager model's: the measurements behind the closed-loop
speed-up's ceiling (benchmarks/closed_loop.py: the model is about 55 % of a learned drive's CPU).

    python benchmarks/inference_paths.py [--frames 100] [--repeats 60] [--compile]

Paths, timed in rounds in this one process (alternating, so load drifts hit them alike), each on
the committed sample's frames (datasets/sample, the agent's batch 1):
- eager: the module under `torch.inference_mode` (what the agent runs);
- frozen: `torch.jit.trace` + `torch.jit.freeze` + `torch.jit.optimize_for_inference`
  (BatchNorm folded into the convolutions, oneDNN layouts);
- bf16: `torch.autocast("cpu", torch.bfloat16)`;
- batch8: eight frames in one forward pass, per frame (what routes stepped in lockstep would get);
- compiled (with --compile): `torch.compile`, its compile time reported.
Per path: the median latency [ms per frame], its ratio to eager, and the largest absolute
difference from eager over the frames in each output (waypoints [m], density (normalised),
traffic logits). Prints one JSON object.

Measured here (AMD EPYC, one thread, the closed-loop runs on the other core): eager 18.6 ms,
frozen 17.6 (1.05x), bf16 17.7 (1.05x, waypoints off by up to 0.13 m), compiled 14.5 (1.28x,
after a 7 s compile from inductor's cache, about 70 s cold), batch8 11.5 ms a frame (1.62x). With
the model at 55 % of a drive, even batch8 + compiled (at best about 2x on the model) leaves a
drive about 1.4x faster than today's: the 2.5x of issue 30 needs a cheaper model, not a
cheaper path through this one.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parent.parent
OUTPUTS = ("waypoints", "density", "traffic")


def sample_batches(model, frames: int) -> list[dict]:
    """The first `frames` frames of datasets/sample as batch-1 model inputs (no augmentation)."""
    from interfuser_lite.data import MinitownDataset

    data = MinitownDataset(REPO / "datasets" / "sample", augment=False)
    keys = list(model.expected_inputs())
    return [{k: data[i][k][None] for k in keys} for i in range(min(frames, len(data)))]


def frozen_path(model, batch: dict):
    import warnings

    keys = list(batch)

    class Positional(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.model = model

        def forward(self, *xs):
            out = self.model(dict(zip(keys, xs)))
            return tuple(out[k] for k in OUTPUTS)

    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        traced = torch.jit.trace(Positional().eval(), tuple(batch[k] for k in keys), check_trace=False)
        graph = torch.jit.optimize_for_inference(torch.jit.freeze(traced))
    return lambda b: dict(zip(OUTPUTS, graph(*(b[k] for k in keys))))


def bf16_path(model):
    def forward(b):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return {k: v.float() for k, v in model(b).items() if k in OUTPUTS}
    return forward


def batch8_path(model, batches: list[dict]):
    """Per frame i: frames i..i+7 in one forward, row 0 returned (the latency is divided by 8)."""
    index = {id(b): i for i, b in enumerate(batches)}

    def forward(b):
        i = index[id(b)]
        group = [batches[(i + j) % len(batches)] for j in range(8)]
        out = model({k: torch.cat([g[k] for g in group]) for k in b})
        return {k: out[k][:1] for k in OUTPUTS}
    return forward


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100, help="sample frames whose outputs are compared "
                        "(the committed sample has 100)")
    parser.add_argument("--repeats", type=int, default=60, help="timed calls per path (in 4 rounds)")
    parser.add_argument("--compile", action="store_true", help="also torch.compile (about a minute to compile)")
    args = parser.parse_args()
    from interfuser_lite.model import load_checkpoint

    torch.set_num_threads(1)
    model = load_checkpoint().eval()
    batches = sample_batches(model, args.frames)
    paths = {"eager": model, "frozen": frozen_path(model, batches[0]), "bf16": bf16_path(model),
             "batch8": batch8_path(model, batches)}
    compile_s = None
    if args.compile:
        t = time.perf_counter()
        paths["compiled"] = torch.compile(model)
        with torch.inference_mode():
            paths["compiled"](batches[0])
        compile_s = round(time.perf_counter() - t, 1)
    per_frame = {"batch8": 8}
    with torch.inference_mode():
        reference = [model(b) for b in batches]
        diffs = {name: {k: max(float((fn(b)[k].float() - r[k]).abs().max()) for b, r in zip(batches, reference))
                        for k in OUTPUTS} for name, fn in paths.items()}
        times: dict[str, list[float]] = {name: [] for name in paths}
        rounds = 4
        for _ in range(rounds):
            for name, fn in paths.items():
                for i in range(max(1, args.repeats // rounds)):
                    b = batches[i % len(batches)]
                    t = time.perf_counter()
                    fn(b)
                    times[name].append((time.perf_counter() - t) / per_frame.get(name, 1))
    eager_ms = statistics.median(times["eager"]) * 1000
    report = {name: {"ms_per_frame": round(statistics.median(ts) * 1000, 2),
                     "speedup_over_eager": round(eager_ms / (statistics.median(ts) * 1000), 2),
                     "max_abs_diff": {k: float(f"{v:.2e}") for k, v in diffs[name].items()}}
              for name, ts in times.items()}
    if compile_s is not None:
        report["compiled"]["compile_s"] = compile_s
    print(json.dumps({"frames": len(batches), "threads": 1, "paths": report}, indent=2))


if __name__ == "__main__":
    main()
