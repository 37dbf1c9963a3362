"""Each loss term on hand-made tensors against a hand computation (paper appendix A)."""
from __future__ import annotations

import math

import pytest
import torch

from interfuser_lite.training import losses


def density(B=1, R=4):
    return torch.zeros(B, R, R, 7)


def test_waypoint_loss_mean_and_sum_forms():
    pred = torch.zeros(2, 3, 2)
    target = torch.zeros(2, 3, 2)
    target[0, 0] = torch.tensor([1.0, -2.0])  # |1| + |-2| = 3
    target[0, 2] = torch.tensor([0.5, 0.0])  # 0.5
    target[1, 1] = torch.tensor([0.0, 4.0])  # 4
    # "sum" (appendix A.1 as printed): sample 0: 3.5, sample 1: 4 -> mean over the batch 3.75
    assert losses.waypoint_loss(pred, target, reduction="sum").item() == pytest.approx(3.75)
    # "mean" (the reference's nn.L1Loss, the default): 7.5 / (2 * 3 * 2) numbers
    assert losses.waypoint_loss(pred, target).item() == pytest.approx(7.5 / 12)
    with pytest.raises(ValueError, match="reduction"):
        losses.waypoint_loss(pred, target, reduction="max")


def test_probability_loss_weighs_positives_and_negatives_equally():
    target = density()
    pred = density()
    target[0, 0, 0, 0] = 1.0  # one positive cell, predicted 0.2 -> error 0.8
    pred[0, 0, 0, 0] = 0.2
    pred[0, 1:, :, 0] = 0.1  # 12 of the 15 negatives predicted 0.1 -> negative mean 12 * 0.1 / 15
    expected = 0.5 * (12 * 0.1 / 15 + 0.8)
    assert losses.probability_loss(pred, target).item() == pytest.approx(expected)
    # Balanced: adding many more (correct) negative cells leaves the positive half at 0.4.
    big_t, big_p = density(R=20), density(R=20)
    big_t[0, 0, 0, 0], big_p[0, 0, 0, 0] = 1.0, 0.2
    assert losses.probability_loss(big_p, big_t).item() == pytest.approx(0.4)


def test_probability_loss_soft_labels_are_positive_and_empty_sets_are_zero():
    target, pred = density(), density()
    target[0, 2, 3, 0] = 0.5  # a soft label (sqrt(0.5 / d) at d = 2 m) is a positive cell
    assert losses.positive_cells(target).sum() == 1
    assert losses.probability_loss(pred, target).item() == pytest.approx(0.5 * 0.5)
    # No object anywhere: only the negative half, the positive mean of an empty set is 0.
    pred[..., 0] = 0.3
    assert losses.probability_loss(pred, density()).item() == pytest.approx(0.5 * 0.3)


def test_meta_loss_ignores_negative_cells():
    target, pred = density(B=2), density(B=2)
    target[0, 1, 1, 0] = 1.0
    target[0, 1, 1, 1:] = torch.tensor([0.5, -0.5, 0.1, 1.0, 0.4, 0.0])  # sum |.| = 2.5
    target[1, 3, 0, 0] = 0.6
    target[1, 3, 0, 3] = 1.5  # sum |.| = 1.5
    pred[0, 0, 0, 1:] = 100.0  # a wild meta prediction on a negative cell: ignored
    pred[1, 2, 2, 1:] = -7.0
    assert losses.meta_loss(pred, target).item() == pytest.approx((2.5 + 1.5) / 2)
    assert losses.meta_loss(pred, density(B=2)).item() == 0.0  # no positives -> 0
    assert losses.density_loss(pred, target).item() == pytest.approx(
        losses.probability_loss(pred, target).item() + 2.0
    )


def test_traffic_loss_is_weighted_bce():
    logits = torch.tensor([[0.0, 2.0, -1.0], [1.0, 0.0, 3.0]])
    target = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])

    def bce(z, y):
        p = 1 / (1 + math.exp(-z))
        return -(y * math.log(p) + (1 - y) * math.log(1 - p))

    per = [sum(bce(logits[b, k].item(), target[b, k].item()) for b in range(2)) / 2 for k in range(3)]
    parts = losses.traffic_losses(logits, target)
    assert parts["light"].item() == pytest.approx(per[0])
    assert parts["stop"].item() == pytest.approx(per[1])
    assert parts["junction"].item() == pytest.approx(per[2])
    assert losses.traffic_loss(logits, target).item() == pytest.approx(0.2 * per[0] + 0.01 * per[1] + 0.1 * per[2])


def test_total_loss_combines_with_paper_weights():
    torch.manual_seed(0)
    pred = {"waypoints": torch.randn(2, 10, 2), "density": torch.rand(2, 20, 20, 7), "traffic": torch.randn(2, 3)}
    target = {"waypoints": torch.randn(2, 10, 2), "density": torch.zeros(2, 20, 20, 7),
              "traffic": torch.tensor([[1.0, 0, 1], [0, 0, 1]])}
    target["density"][:, 5:8, 9:11] = torch.rand(2, 3, 2, 7) + 0.1
    loss, parts = losses.total_loss(pred, target)
    l_pt = losses.waypoint_loss(pred["waypoints"], target["waypoints"])
    l_map = losses.density_loss(pred["density"], target["density"])
    l_tf = losses.traffic_loss(pred["traffic"], target["traffic"])
    assert loss.item() == pytest.approx((0.4 * l_pt + 0.4 * l_map + 1.0 * l_tf).item(), rel=1e-6)
    assert parts["total"] == pytest.approx(loss.item())
    assert parts["map"] == pytest.approx(parts["prob"] + parts["meta"], rel=1e-6)
    assert set(parts) == {"total", "pt", "map", "prob", "meta", "tf", "light", "stop", "junction"}


def test_total_loss_rejects_mismatched_shapes():
    pred = {"waypoints": torch.zeros(2, 10, 2), "density": torch.zeros(2, 20, 20, 7), "traffic": torch.zeros(2, 3)}
    target = dict(pred, waypoints=torch.zeros(2, 8, 2))
    with pytest.raises(ValueError, match="waypoints"):
        losses.total_loss(pred, target)
    with pytest.raises(ValueError, match="traffic"):
        losses.total_loss({k: v for k, v in pred.items() if k != "traffic"}, pred)


def test_traffic_pos_weight_scales_only_the_positive_term():
    logits = torch.tensor([[0.3, -1.0, 2.0], [-0.5, 0.7, 0.1]])
    target = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    plain = losses.traffic_losses(logits, target)
    w = torch.tensor([1.0, 10.0, 3.0])
    weighted = losses.traffic_losses(logits, target, pos_weight=w)
    assert weighted["light"].item() == pytest.approx(plain["light"].item())   # weight 1 changes nothing
    # stop: sample 0 is a negative (unchanged), sample 1 a positive (x10)
    neg = torch.nn.functional.softplus(torch.tensor(-1.0))
    pos = torch.nn.functional.softplus(torch.tensor(-0.7))
    assert weighted["stop"].item() == pytest.approx(((neg + 10 * pos) / 2).item(), rel=1e-6)
    loss, _ = losses.total_loss({"waypoints": torch.zeros(2, 10, 2), "density": torch.zeros(2, 20, 20, 7),
                                 "traffic": logits},
                                {"waypoints": torch.zeros(2, 10, 2), "density": torch.zeros(2, 20, 20, 7),
                                 "traffic": target}, traffic_pos_weight=w)
    assert loss.item() > losses.total_loss({"waypoints": torch.zeros(2, 10, 2), "density": torch.zeros(2, 20, 20, 7),
                                            "traffic": logits},
                                           {"waypoints": torch.zeros(2, 10, 2), "density": torch.zeros(2, 20, 20, 7),
                                            "traffic": target})[0].item()


def test_object_balanced_map_loss_weighs_a_pedestrian_as_much_as_a_car():
    """A car covering 8 cells and a pedestrian covering 1, both missed: in the paper's pooled
    positive mean the pedestrian is 1/9 of the error; object-balanced, half of it."""
    target, pred = density(R=8), density(R=8)
    car_half = (2.0 / 2.5, 1.0)      # half-length 2 m, half-width 1 m (model units: / 2.5, / 1): 8 m^2
    target[0, 0:2, 0:4, 0] = 1.0
    target[0, 0:2, 0:4, 4], target[0, 0:2, 0:4, 5] = car_half
    target[0, 6, 6, 0] = 1.0         # a pedestrian, half extents 0.3 m: below one cell, weight 1
    target[0, 6, 6, 4], target[0, 6, 6, 5] = 0.3 / 2.5, 0.3
    pred[0, 0:2, 0:4, 0] = 1.0       # the car found, the pedestrian missed (error 1)
    w = losses.positive_weights(target, object_power=1.0)
    assert w[0, 0, 0].item() == pytest.approx(1 / 8) and w[0, 6, 6].item() == 1.0
    assert w.sum().item() == pytest.approx(2.0)                           # two objects
    assert losses.probability_loss(pred, target).item() == pytest.approx(0.5 * 1 / 9)
    assert losses.probability_loss(pred, target, object_power=1.0).item() == pytest.approx(0.5 * 1 / 2)
    # The switch off is the paper's loss, term by term.
    assert losses.total_loss({"waypoints": torch.zeros(1, 2, 2), "density": pred, "traffic": torch.zeros(1, 3)},
                             {"waypoints": torch.ones(1, 2, 2), "density": target, "traffic": torch.ones(1, 3)},
                             object_power=0.0)[1]["prob"] == pytest.approx(0.5 / 9)
    # Meta (pred 0): each car cell errs by 0.8 + 1.0, the pedestrian's by 0.12 + 0.3; one weight per object.
    assert losses.meta_loss(pred, target, object_power=1.0).item() == pytest.approx((1.8 + 0.42) / 2)
    assert losses.meta_loss(pred, target).item() == pytest.approx((8 * 1.8 + 0.42) / 9)
    # Power 0.5 lies between: each car cell weighs 1 / sqrt(8), so the car counts sqrt(8) = 2.83 to the pedestrian's 1.
    w_half = losses.positive_weights(target, object_power=0.5)
    assert w_half[0, 0, 0].item() == pytest.approx(8 ** -0.5) and w_half[0, 6, 6].item() == 1.0
    assert losses.probability_loss(pred, target, object_power=0.5).item() == pytest.approx(0.5 / (1 + 8 ** 0.5))
    with pytest.raises(ValueError, match="object_power"):
        losses.positive_weights(target, object_power=-1.0)


def test_negative_weight_scales_the_empty_cells_mean_only():
    """One phantom (0.8 on an empty cell) and one object found exactly: only the negative mean is
    non-zero, so the loss grows with the weight; the positive mean is left alone."""
    target, pred = density(R=4), density(R=4)
    target[0, 1, 1, 0] = 1.0
    pred[0, 1, 1, 0] = 1.0
    pred[0, 3, 3, 0] = 0.8
    neg_mean = 0.8 / 15
    assert losses.probability_loss(pred, target).item() == pytest.approx(0.5 * neg_mean)
    assert losses.probability_loss(pred, target, negative_weight=10.0).item() == pytest.approx(5 * neg_mean)
    pred[0, 3, 3, 0], pred[0, 1, 1, 0] = 0.0, 0.4         # the object under-predicted: the weight changes nothing
    assert losses.probability_loss(pred, target, negative_weight=10.0).item() == pytest.approx(0.5 * 0.6)
    with pytest.raises(ValueError, match="negative_weight"):
        losses.probability_loss(pred, target, negative_weight=0.0)
