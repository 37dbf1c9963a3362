"""training.diagnosis (benchmarks/waypoint_split.py): the validation waypoint L1 split by frame kind."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from interfuser_lite.training import diagnosis as ws

REPO = Path(__file__).resolve().parents[1]


def test_frame_kinds_from_the_labels():
    s = 2.0 * np.arange(1, 11)
    straight = np.stack([s, np.zeros(10)], -1)
    left = np.stack([s, 0.05 * s**2], -1)                    # 20 m on, 20 m aside
    wps = np.stack([straight, left, left, straight])
    goal = np.array([[30.0, 0.0], [8.0, 15.0], [10.0, 0.5], [5.0, 40.0]])
    assert ws.frame_kinds(wps, goal).tolist() == [0, 1, 2, 0]   # a straight plan with a goal aside is straight


def test_split_shares_add_up_to_the_overall_l1():
    l1 = np.array([0.2, 0.4, 3.0, 1.0])
    out = ws.waypoint_split(l1, np.array([0, 0, 2, 1]))
    assert out["waypoint_l1_m"] == pytest.approx(l1.mean())
    kinds = out["kinds"]
    assert sum(k["share"] for k in kinds.values()) == pytest.approx(1.0)
    assert sum(k["share_of_l1"] for k in kinds.values()) == pytest.approx(1.0)
    assert sum(k["share"] * k["l1_m"] for k in kinds.values()) == pytest.approx(l1.mean())
    assert kinds["turning, goal straight ahead"]["share_of_l1"] == pytest.approx(3.0 / 4.6)


def test_matches_the_validation_metric_on_the_committed_sample():
    from interfuser_lite.data import MinitownDataset
    from interfuser_lite.model import load_checkpoint
    from interfuser_lite.training.validation import validation_metrics

    sample = str(REPO / "datasets" / "sample")
    frames = ws.per_frame_l1(None, sample, batch_size=25)
    assert frames["l1"].shape == (100,) and frames["goal"].shape == (100, 2)
    loader = torch.utils.data.DataLoader(MinitownDataset(sample, split="val"), batch_size=100)
    metrics = validation_metrics(load_checkpoint(), loader, torch.device("cpu"))
    assert frames["l1"].mean() == pytest.approx(metrics["waypoint_l1_m"], rel=1e-4)
