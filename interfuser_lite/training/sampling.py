"""Which training frames a run draws, in which order, and with which weights (docs/DESIGN.md section 5).

`EpochSampler` gives each process its share of one epoch's seeded permutation (so a run
resumed mid-epoch sees exactly the frames it would have seen); `turn_weights` and
`traffic_pos_weight` are the two recipe switches not in the paper (`--turn-weight`,
`--balance-traffic`), computed from the training set's labels (`label_arrays`); `prefetched`
reads the next batch while this one trains, where a core is free for it (`prefetch_helps`).
"""
from __future__ import annotations

import os
import queue
import threading
from collections.abc import Iterable, Iterator

import numpy as np
import torch

TURN_LATERAL_M = 4.0  # [m] a frame "turns" when its last waypoint (20 m ahead) lies this far to a side


def label_arrays(dataset, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Per-frame label arrays of a data set, in index order: {key: (N, ...)}.

    A MinitownDataset is read shard by shard (labels only, no images decoded); any other
    data set item by item."""
    parts: dict[str, list] = {k: [] for k in keys}
    if not hasattr(dataset, "shard_arrays"):
        items = [dataset[i] for i in range(len(dataset))]
        return {k: np.stack([np.asarray(it[k]) for it in items]) for k in keys}
    for s in range(len(dataset.shards)):
        arrays = dataset.shard_arrays(s)
        for k in keys:
            parts[k].append(np.asarray(arrays[k]))
    return {k: np.concatenate(v) for k, v in parts.items()}


def traffic_pos_weight(traffic: np.ndarray, max_weight: float = 100.0) -> torch.Tensor:
    """(3,) negative/positive ratio of each traffic output over the training frames (N, 3), capped."""
    pos = traffic.astype(np.float64).mean(axis=0)
    ratio = (1.0 - pos) / np.maximum(pos, 1e-6)
    return torch.tensor(np.clip(ratio, 1.0, max_weight), dtype=torch.float32)


def turn_weights(waypoints: np.ndarray, traffic: np.ndarray, weight: float) -> np.ndarray:
    """(N,) sampling weight per frame: `weight` where the plan turns (|y| of the last waypoint
    > TURN_LATERAL_M) or the ego is in a junction, 1 elsewhere. waypoints (N, 10, 2) ego [m]."""
    turning = (np.abs(waypoints[:, -1, 1]) > TURN_LATERAL_M) | (traffic[:, 2] > 0.5)
    return np.where(turning, float(weight), 1.0)


class EpochSampler(torch.utils.data.Sampler):
    """This process's share of one epoch's seeded permutation, optionally skipping batches.

    The order of epoch e is randperm(n) seeded by (seed, e), so a run resumed mid-epoch
    sees exactly the frames it would have seen; under DDP rank r takes every world-th
    index (the DistributedSampler rule), cut to whole batches so every rank steps alike.
    """

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 weights: np.ndarray | None = None):
        self.n, self.batch_size, self.seed, self.rank, self.world = n, batch_size, seed, rank, world
        self.batches_per_epoch = n // world // batch_size
        self.epoch, self.skip_batches = 0, 0
        # weights (n,): an epoch is n draws with replacement, frame i with probability ~ weights[i]
        self.weights = None if weights is None else torch.as_tensor(np.asarray(weights, dtype=np.float64))

    def set_epoch(self, epoch: int, skip_batches: int = 0) -> None:
        self.epoch, self.skip_batches = epoch, skip_batches

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        if self.weights is None:
            perm = torch.randperm(self.n, generator=g)
        else:
            perm = torch.multinomial(self.weights, self.n, replacement=True, generator=g)
        mine = perm[self.rank :: self.world][: self.batches_per_epoch * self.batch_size]
        return iter(mine[self.skip_batches * self.batch_size :].tolist())

    def __len__(self) -> int:
        return (self.batches_per_epoch - self.skip_batches) * self.batch_size


def prefetch_helps(threads: int) -> bool:
    """Whether a loading thread can overlap the step: only with a core free beside torch's `threads`.
    With every core computing it takes one from a step thread, and each parallel op waits for that
    thread (2 threads on 2 cores: 0.74x to 0.86x of loading, then stepping; benchmarks/model.py)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return threads < cores


def prefetched(batches: Iterable, depth: int = 1) -> Iterator:
    """`batches` in the same order, read `depth` ahead in a background thread, so that loading
    and augmenting the next batch (numpy and torch ops, which release the GIL) overlaps this
    step. Leaving the loop early stops the thread; an error in it is raised here."""
    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    end = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                items.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for batch in batches:
                if not put(batch):
                    return
            put(end)
        except BaseException as err:   # noqa: BLE001 - handed to the consumer, raised there
            put(err)

    thread = threading.Thread(target=work, name="prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item = items.get()
            if item is end:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join()
