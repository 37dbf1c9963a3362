"""InterFuserLite sizes and speed on 2 CPU threads: parameters, training step, inference, and
training throughput end to end.

    python benchmarks/model.py [--presets lite,paper] [--repeats 7] [--threads 2]
                               [--end-to-end DATA] [--variants baseline,prefetch,prefetch+compile]
                               [--against REV [--runs 2]]

Prints one JSON object: per preset the parameter count (and the paper's 52,935,567 for
comparison), the median wall time of one training step (batch 32: forward, the paper's
loss, backward, gradient clipping, AdamW step) and the median latency of single-frame
inference (eval mode, no_grad). Targets for lite: step <= 1.0 s, inference <= 20 ms.
The paper preset is timed with fewer repeats (a step takes tens of seconds on a CPU).

Training samples/s: of the step alone (BATCH / step time) and, with --end-to-end DATA, as the
trainer runs: the lite model fed by a MinitownDataset with augmentation through the trainer's
sampler and DataLoader (workers 0, the shipped recipe), so that reading and augmenting batches
counts. Each variant (`baseline`: load, then step; `prefetch`: the trainer's default, the next
batch loaded in a thread meanwhile; `+compile`: torch.compile, after its first step) runs in
rounds, alternating, in this one process; the figure is the median over rounds, and every
variant's first step on one fixed batch from the same initial weights must give the baseline's
losses (`same_losses`).

Before and after a change: `--against REV` runs this benchmark at git revision REV (its own
code, from `git archive`) and in this tree in turn, `--runs` fresh processes each, and reports
this tree's samples/s over REV's trainer (its `prefetch` variant) and whether this tree's first
step gives REV's losses on the same fixed batch (`same_losses_as_rev`).

Not a variant: the channels-last layout (about 10% faster steps here, but torch 2.13's oneDNN
corrupts memory in its backward for narrow convolutions, 8 channels: "double free or corruption").
"""
from __future__ import annotations

import argparse
import functools
import io
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import torch
from tqdm import tqdm

from interfuser_lite import fast_mode
from interfuser_lite.model import PAPER_PARAMETERS, PRESETS, InterFuserLite, ModelConfig, count_parameters
from interfuser_lite.training.losses import total_loss
from interfuser_lite.training.recipe import parameter_groups, train_step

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


def end_to_end(root: str, variants: list[str], steps: int, rounds: int) -> dict:
    """Samples/s of each training variant, data loading included (module docstring)."""
    from torch.utils.data import DataLoader

    from interfuser_lite.data import MinitownDataset
    from interfuser_lite.training.sampling import EpochSampler, prefetched
    from interfuser_lite.training.validation import to_device

    cfg = PRESETS["lite"]
    data = MinitownDataset(root, augment=True, seed=0)
    fixed = to_device(next(iter(DataLoader(data, batch_size=BATCH))), torch.device("cpu"))
    runs, out = {}, {}
    for name in variants:
        torch.manual_seed(0)
        model = InterFuserLite(cfg).train()
        optimizer = torch.optim.AdamW(parameter_groups(model, 1e-4, 0.4, 0.05))
        stepper = torch.compile(model) if "compile" in name else model
        t = time.perf_counter()
        first = train_step(stepper, fixed, optimizer, 10.0)   # compiles, for +compile
        loader = DataLoader(data, batch_size=BATCH, sampler=EpochSampler(len(data), BATCH, seed=0), drop_last=True,
                            num_workers=0)
        runs[name] = (stepper, optimizer, loader)
        out[name] = {"first_step_s": round(time.perf_counter() - t, 2), "first_step_losses": first, "per_step_s": []}
    for _ in range(rounds):
        for name, (stepper, optimizer, loader) in runs.items():
            batches = prefetched(loader) if "prefetch" in name else iter(loader)
            t = time.perf_counter()
            for i, batch in enumerate(batches):
                train_step(stepper, to_device(batch, torch.device("cpu")), optimizer, 10.0)
                if i + 1 == steps:
                    break
            out[name]["per_step_s"].append((time.perf_counter() - t) / steps)
            if hasattr(batches, "close"):
                batches.close()
    base = out[variants[0]]
    for name, r in out.items():
        r["samples_per_s"] = round(BATCH / statistics.median(r["per_step_s"]), 2)
        r["vs_" + variants[0]] = round(r["samples_per_s"] / base["samples_per_s"], 3)
        r["same_losses"] = all(abs(r["first_step_losses"][k] - v) <= 1e-4 * max(1.0, abs(v))
                               for k, v in base["first_step_losses"].items() if k != "grad_norm")
        r["per_step_s"] = [round(x, 3) for x in r["per_step_s"]]
        r["first_step_losses"] = {k: round(v, 5) for k, v in r["first_step_losses"].items()}
    return {"data": root, "frames": len(data), "batch": BATCH, "steps_per_round": steps, "rounds": rounds,
            "variants": out}


def against(rev: str, args: argparse.Namespace) -> dict:
    """This benchmark run at git revision `rev` and here, in turn (rev, here, rev, here ...), each a
    fresh process with the same arguments (rev times its trainer's loading as it was: variants
    `baseline,prefetch`). Returns both trees' end-to-end figures and here's samples/s over rev's."""
    repo = Path(__file__).resolve().parent.parent
    common = ["--presets", args.presets, "--repeats", str(args.repeats), "--threads", str(args.threads),
              "--end-to-end", str(Path(args.end_to_end).resolve()), "--steps", str(args.steps),
              "--rounds", str(args.rounds)]
    with tempfile.TemporaryDirectory(prefix="bench-rev-") as tmp:
        tree = subprocess.run(["git", "-C", str(repo), "archive", rev], capture_output=True, check=True).stdout
        tarfile.open(fileobj=io.BytesIO(tree)).extractall(tmp, filter="data")
        figures: dict[str, list[dict]] = {"rev": [], "here": []}
        for _ in tqdm(range(args.runs), desc=f"{rev} vs here", unit="pair"):
            for name, root, variants in (("rev", Path(tmp), "baseline,prefetch"), ("here", repo, args.variants)):
                # PYTHONPATH puts that tree's package before the editable install of this one.
                out = subprocess.run([sys.executable, str(root / "benchmarks" / "model.py"), *common,
                                      "--variants", variants], env={**os.environ, "PYTHONPATH": str(root)},
                                     cwd=root, capture_output=True, text=True, check=True)
                figures[name].append(json.loads(out.stdout)["end_to_end"]["variants"])
    median = {name: {v: statistics.median(run[v]["samples_per_s"] for run in runs)
                     for v in runs[0]} for name, runs in figures.items()}
    reference = figures["rev"][0]["baseline"]["first_step_losses"]
    same = {v: all(abs(figures["here"][0][v]["first_step_losses"][k] - x) <= 1e-4 * max(1.0, abs(x))
                   for k, x in reference.items() if k != "grad_norm") for v in median["here"]}
    return {"rev": rev, "runs": args.runs, "samples_per_s": median, "same_losses_as_rev": same,
            "here_vs_rev_prefetch": {v: round(x / median["rev"]["prefetch"], 3) for v, x in median["here"].items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", default="lite,paper")
    parser.add_argument("--repeats", type=int, default=3 if fast_mode() else 7)
    parser.add_argument("--threads", type=int, default=THREADS, help="torch threads (default: the laptop's 2)")
    parser.add_argument("--end-to-end", default=None, metavar="DATA",
                        help="also time training end to end on this data set (e.g. datasets/minitown)")
    parser.add_argument("--variants", default="baseline,prefetch", help="end-to-end variants, the first is the "
                        "reference: baseline, prefetch, prefetch+compile, compile")
    parser.add_argument("--steps", type=int, default=8, help="end-to-end steps per variant and round")
    parser.add_argument("--rounds", type=int, default=3 if fast_mode() else 5)
    parser.add_argument("--against", default=None, metavar="REV",
                        help="with --end-to-end: also run this benchmark at git revision REV, in turn with this "
                             "tree, --runs times each, and report this tree's samples/s over REV's")
    parser.add_argument("--runs", type=int, default=2, help="--against: processes of each tree, in turn")
    args = parser.parse_args()
    if args.against:
        if not args.end_to_end:
            parser.error("--against compares end-to-end figures: give --end-to-end DATA too")
        print(json.dumps(against(args.against, args), indent=2))
        return
    torch.set_num_threads(args.threads)
    result = {"threads": args.threads, "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
              "load_average_1min": round(os.getloadavg()[0], 2)}
    for name in args.presets.split(","):
        result[name] = bench(name, args.repeats)
        result[name]["train_samples_per_s_step_alone"] = round(BATCH / result[name]["train_step_batch32_s"], 2)
    if args.end_to_end:
        result["end_to_end"] = end_to_end(args.end_to_end, args.variants.split(","), args.steps, args.rounds)
    result["lite_targets_met"] = (
        result["lite"]["train_step_batch32_s"] <= 1.0 and result["lite"]["inference_single_frame_ms"] <= 20.0
        if "lite" in result else None
    )
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
