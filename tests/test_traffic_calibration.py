"""training.diagnosis (benchmarks/traffic_calibration.py): ranking (AUC) against threshold (balanced
accuracy at logit 0), per weather."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from interfuser_lite.training import diagnosis as tc

REPO = Path(__file__).resolve().parents[1]


def test_auc_and_balanced_accuracy_on_known_cases():
    truth = np.array([False, False, True, True])
    assert tc.roc_auc(np.array([0.0, 1.0, 2.0, 3.0]), truth) == 1.0
    assert tc.roc_auc(np.array([3.0, 2.0, 1.0, 0.0]), truth) == 0.0
    assert tc.roc_auc(np.zeros(4), truth) == 0.5                      # ties count half
    assert tc.balanced_accuracy(np.array([False, True, True, True]), truth) == pytest.approx(0.75)
    assert np.isnan(tc.balanced_accuracy(truth, np.ones(4, bool)))     # no negatives: undefined


def test_a_shifted_weather_is_told_apart_from_a_blind_one():
    # "night": positives ranked above negatives but all below logit 0 (calibration);
    # "fog": positives and negatives drawn alike (blind).
    rng = np.random.default_rng(0)
    n = 400
    truth = rng.random((2 * n, 3)) < 0.3
    logits = np.where(truth, 2.0, -4.0) + rng.normal(0, 0.5, (2 * n, 3))
    logits[n:] = rng.normal(-3.0, 1.0, (n, 3))
    weather = np.array(["night"] * n + ["fog"] * n)
    logits[:n] -= 3.0                                                  # night: every logit 3 lower
    out = tc.traffic_calibration(logits, truth, weather)
    for name in tc.OUTPUTS:
        night, fog = out[name]["by_weather"]["night"], out[name]["by_weather"]["fog"]
        assert night["auc"] > 0.99 and night["balanced_accuracy_at_0"] < 0.6 and night["positive_logit_median"] < 0
        assert abs(fog["auc"] - 0.5) < 0.1
        assert out[name]["best_balanced_accuracy_on_this_set"] >= out[name]["balanced_accuracy_at_0"]


def test_runs_on_the_committed_sample_with_the_shipped_checkpoint():
    arrays = tc.traffic_logits(None, str(REPO / "datasets" / "sample"), batch_size=25)
    assert arrays["logits"].shape == arrays["truth"].shape == (100, 3)
    out = tc.traffic_calibration(arrays["logits"], arrays["truth"], arrays["weather"])
    assert set(out) == set(tc.OUTPUTS) and set(out["light"]["by_weather"]) == set(arrays["weather"].tolist())
