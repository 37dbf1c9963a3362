"""InterFuserLite sizes and speed on 2 CPU threads: parameters, training step, inference.

    python benchmarks/model.py [--presets lite,paper] [--repeats 7]

Prints one JSON object: per preset the parameter count (and the paper's 52,935,567 for
comparison), the median wall time of one training step (batch 32: forward, the paper's
loss, backward, gradient clipping, AdamW step) and the median latency of single-frame
inference (eval mode, no_grad). Targets for lite: step <= 1.0 s, inference <= 20 ms.
The paper preset is timed with fewer repeats (a step takes tens of seconds on a CPU).
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import statistics
import time

import torch

from interfuser_lite import fast_mode
from interfuser_lite.losses import total_loss
from interfuser_lite.model import PAPER_PARAMETERS, PRESETS, InterFuserLite, ModelConfig, count_parameters
from interfuser_lite.train import parameter_groups, train_step

THREADS = 2  # the course's laptop budget
BATCH = 32  # training batch for the step time


def make_batch(cfg: ModelConfig, B: int, seed: int = 0) -> dict:
    """Random inputs and plausible targets with the data set's shapes."""
    g = torch.Generator().manual_seed(seed)
    batch = {s: torch.randn(B, 3, cfg.input_size(s), cfg.input_size(s), generator=g) for s in cfg.sensors}
    batch["goal"] = torch.randn(B, 2, generator=g) * 20
    batch["waypoints"] = torch.cumsum(torch.rand(B, 10, 2, generator=g), dim=1)
    density = torch.zeros(B, 20, 20, 7)
    density[:, 5:8, 8:12] = torch.rand(B, 3, 4, 7, generator=g)
    batch["density"] = density
    batch["traffic"] = (torch.rand(B, 3, generator=g) < 0.3).float()
    return batch


def timed(fn, repeats: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return times


def bench(name: str, repeats: int) -> dict:
    cfg = PRESETS[name]
    torch.manual_seed(0)
    model = InterFuserLite(cfg)
    n_params = count_parameters(model)
    heavy = cfg.camera_backbone != "lite"
    train_repeats, warmup = (max(1, repeats // 3), 1) if heavy else (repeats, 2)

    batch = make_batch(cfg, BATCH)
    optimizer = torch.optim.AdamW(parameter_groups(model, 1e-4, 0.4, 0.05))
    model.train()
    step_times = timed(functools.partial(train_step, model, batch, optimizer, 10.0), train_repeats, warmup)
    del optimizer  # free its state before the inference timings

    model.eval()
    one = {k: v[:1] for k, v in make_batch(cfg, 1, seed=1).items()}
    with torch.no_grad():
        infer_times = timed(lambda: model(one), repeats * 3, 3)
    _, parts = total_loss(model(one), one)  # sanity: the loss runs on the outputs
    return {
        "parameters": n_params,
        "paper_parameters": PAPER_PARAMETERS,
        "parameters_vs_paper": round(n_params / PAPER_PARAMETERS, 4),
        "train_step_batch32_s": round(statistics.median(step_times), 4),
        "train_step_runs": len(step_times),
        "inference_single_frame_ms": round(1000 * statistics.median(infer_times), 2),
        "inference_runs": len(infer_times),
        "tokens": model.n_tokens,
        "d_model": cfg.d_model,
        "layers": [cfg.n_encoder_layers, cfg.n_decoder_layers],
        "backbones": [cfg.camera_backbone, cfg.lidar_backbone],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", default="lite,paper")
    parser.add_argument("--repeats", type=int, default=3 if fast_mode() else 7)
    args = parser.parse_args()
    torch.set_num_threads(THREADS)
    result = {"threads": THREADS, "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
              "load_average_1min": round(os.getloadavg()[0], 2)}
    for name in args.presets.split(","):
        result[name] = bench(name, args.repeats)
    result["lite_targets_met"] = (
        result["lite"]["train_step_batch32_s"] <= 1.0 and result["lite"]["inference_single_frame_ms"] <= 20.0
        if "lite" in result else None
    )
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
