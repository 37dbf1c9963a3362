"""Lesson 05's checks (interfuser_lite.checks.lesson05) are tested like code.

Each test below feeds a check one mistake a learner is likely to make and asserts the outcome and
the "Likely mistake: ..." line that names it (the table of docs/CHECKS.md lists them). CASES holds
the references and the wrong answers that need no diagnosis, {module: {exercise: (reference,
[(wrong answer, outcome, phrase)])}}; the generic tests of tests/test_checks.py run them (the
reference passes, the stub is "not attempted").
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from check_diagnosis import assert_diagnosed

from interfuser_lite.checks import lesson05
from interfuser_lite.training import losses

torch.set_num_threads(1)
check = lesson05.check


# ---------------------------------------------------------------- wrong answers a learner may write
def _waypoints_reference(queries, goal, head):
    return head(queries, goal)


def _waypoints(kind):
    def fn(queries, goal, head):
        g = goal if kind == "goal_unscaled" else goal / head.goal_scale_m
        h0 = head.goal_embedding(g) if kind == "no_unsqueeze" else head.goal_embedding(g).unsqueeze(0)
        out, _ = head.gru(queries) if kind == "no_h0" else head.gru(queries, h0)
        disp = head.to_displacement(out)
        if kind == "absolute":
            return disp
        if kind == "wrong_axis":
            return torch.cumsum(disp, dim=-1)
        if kind == "from_origin":
            points, position = [], torch.zeros_like(disp[:, 0])
            for t in range(disp.shape[1]):   # a loop that appends before it moves
                points.append(position)
                position = position + disp[:, t]
            return torch.stack(points, 1)
        if kind == "list":
            return list(torch.cumsum(disp, 1))
        return torch.cumsum(disp, 1)
    return fn


def _density(kind):
    def fn(pred, target):
        err = (pred[..., 0] - target[..., 0]) ** 2 if kind == "squared" else (pred[..., 0] - target[..., 0]).abs()
        pos = target[..., 0] > (0.5 if kind == "pos_half" else 0)
        neg = ~pos
        if kind == "plain_mean":
            l_prob = err.mean()
        elif kind == "occupied_only":
            l_prob = err[pos].sum() / pos.sum().clamp(min=1)
        elif kind == "no_half":
            l_prob = err[neg].sum() / neg.sum().clamp(min=1) + err[pos].sum() / pos.sum().clamp(min=1)
        elif kind == "per_sample":
            l_prob = 0.5 * ((err * neg).sum((1, 2)) / neg.sum((1, 2)).clamp(min=1)
                            + (err * pos).sum((1, 2)) / pos.sum((1, 2)).clamp(min=1))   # (B,): not reduced
        elif kind == "no_clamp":
            l_prob = 0.5 * (err[neg].mean() + err[pos].mean())
        else:
            l_prob = 0.5 * (err[neg].sum() / neg.sum().clamp(min=1) + err[pos].sum() / pos.sum().clamp(min=1))
        meta = (pred[..., 1:] - target[..., 1:]).abs() ** (2 if kind == "squared" else 1)
        meta = meta.mean(-1) if kind == "meta_mean" else meta.sum(-1)
        if kind == "no_meta":
            return l_prob
        if kind == "meta_all":
            return l_prob + meta.mean()
        if kind == "no_clamp":
            return l_prob + meta[pos].mean()
        if kind == "item":
            return float(l_prob + meta[pos].sum() / pos.sum().clamp(min=1))
        if kind == "per_sample":
            return l_prob
        if kind == "per_map":
            per = [fn_ok(pred[b:b + 1], target[b:b + 1]) for b in range(len(pred))]
            return torch.stack(per).mean()
        return l_prob + meta[pos].sum() / pos.sum().clamp(min=1)

    fn_ok = losses.density_loss
    return fn


def _total(kind):
    def fn(pred, target):
        l_pt = losses.waypoint_loss(pred["waypoints"], target["waypoints"],
                                    reduction="sum" if kind == "pt_sum" else "mean")
        l_map = losses.density_loss(pred["density"], target["density"])
        if kind == "pt_mse":
            l_pt = ((pred["waypoints"] - target["waypoints"]) ** 2).mean()
        logits = torch.sigmoid(pred["traffic"]) if kind == "double_sigmoid" else pred["traffic"]
        bce = (F.binary_cross_entropy_with_logits(logits, target["traffic"]) if kind == "bce_mean" else
               F.binary_cross_entropy_with_logits(logits, target["traffic"], reduction="none").mean(0))
        if kind == "tf_order":          # the weights listed as (light, junction, stop)
            l_tf = 0.2 * bce[0] + 0.1 * bce[1] + 0.01 * bce[2]
        elif kind in ("tf_unweighted", "all_ones"):
            l_tf = bce.sum()
        else:
            l_tf = bce.mean() if kind == "tf_mean" else 0.2 * bce[0] + 0.01 * bce[1] + 0.1 * bce[2]
        if kind in ("outer_ones", "all_ones"):
            return l_pt + l_map + l_tf
        if kind == "swapped":
            return 1.0 * l_pt + 0.4 * l_map + 0.4 * l_tf
        if kind == "item":
            return torch.tensor((0.4 * l_pt + 0.4 * l_map + l_tf).item())
        if kind == "float":
            return (0.4 * l_pt + 0.4 * l_map + l_tf).item()
        if kind == "no_pt":
            return 0.4 * l_map + 1.0 * l_tf
        if kind == "no_map":
            return 0.4 * l_pt + 1.0 * l_tf
        if kind == "no_tf":
            return 0.4 * l_pt + 0.4 * l_map
        return 0.4 * l_pt + 0.4 * l_map + 1.0 * l_tf
    return fn


def _total_reference(pred, target):
    return losses.total_loss(pred, target)[0]


def test_gru_waypoints_displacements_not_accumulated():
    assert_diagnosed(check.gru_waypoints(_waypoints("absolute")), "wrong_values", "displacements themselves")


def test_gru_waypoints_cumsum_over_x_and_y():
    assert_diagnosed(check.gru_waypoints(_waypoints("wrong_axis")), "wrong_values", "wrong axis")


def test_gru_waypoints_starts_at_the_origin():
    assert_diagnosed(check.gru_waypoints(_waypoints("from_origin")), "wrong_values", "off by one step")


def test_gru_waypoints_goal_not_scaled():
    assert_diagnosed(check.gru_waypoints(_waypoints("goal_unscaled")), "wrong_values", "goal_scale_m")


def test_gru_waypoints_goal_ignored():
    assert_diagnosed(check.gru_waypoints(_waypoints("no_h0")), "wrong_values", "goal point is ignored")


def test_gru_waypoints_h0_without_layer_axis():
    assert_diagnosed(check.gru_waypoints(_waypoints("no_unsqueeze")), "crashed", ".unsqueeze(0)")


def test_density_map_loss_plain_mean():
    assert_diagnosed(check.density_map_loss(_density("plain_mean")), "wrong_values", "plain mean over all 400 cells")


def test_density_map_loss_empty_cells_forgotten():
    assert_diagnosed(check.density_map_loss(_density("occupied_only")), "wrong_values", "empty cells are missing")


def test_density_map_loss_halves_summed():
    assert_diagnosed(check.density_map_loss(_density("no_half")), "wrong_values", "not their sum")


def test_density_map_loss_meta_forgotten():
    assert_diagnosed(check.density_map_loss(_density("no_meta")), "wrong_values", "meta channels (1-6")


def test_density_map_loss_meta_over_all_cells():
    assert_diagnosed(check.density_map_loss(_density("meta_all")), "wrong_values", "occupied cells only")


def test_density_map_loss_meta_averaged():
    assert_diagnosed(check.density_map_loss(_density("meta_mean")), "wrong_values", "sum the six meta errors")


def test_density_map_loss_occupied_above_half():
    assert_diagnosed(check.density_map_loss(_density("pos_half")), "wrong_values", "not > 0.5")


def test_density_map_loss_squared_error():
    assert_diagnosed(check.density_map_loss(_density("squared")), "wrong_values", "L1 loss")


def test_density_map_loss_map_by_map():
    assert_diagnosed(check.density_map_loss(_density("per_map")), "wrong_values", "pool the cells of the whole batch")


def test_density_map_loss_no_clamp():
    assert_diagnosed(check.density_map_loss(_density("no_clamp")), "wrong_values", "clamp(min=1)")


def test_density_map_loss_not_reduced():
    assert_diagnosed(check.density_map_loss(_density("per_sample")), "wrong_shape", "a reduction is missing")


def test_density_map_loss_item():
    assert_diagnosed(check.density_map_loss(_density("item")), "wrong_type", ".item() or float()")


def test_interfuser_loss_terms_not_weighted():
    assert_diagnosed(check.interfuser_loss(_total("outer_ones")), "wrong_values", "not weighted")


def test_interfuser_loss_no_weights_at_all():
    assert_diagnosed(check.interfuser_loss(_total("all_ones")), "wrong_values", "no weights at all")


def test_interfuser_loss_weights_on_the_wrong_terms():
    assert_diagnosed(check.interfuser_loss(_total("swapped")), "wrong_values", "wrong terms")


def test_interfuser_loss_waypoint_term_forgotten():
    assert_diagnosed(check.interfuser_loss(_total("no_pt")), "wrong_values", "waypoint term is missing")


def test_interfuser_loss_map_term_forgotten():
    assert_diagnosed(check.interfuser_loss(_total("no_map")), "wrong_values", "density-map term is missing")


def test_interfuser_loss_traffic_term_forgotten():
    assert_diagnosed(check.interfuser_loss(_total("no_tf")), "wrong_values", "traffic term is missing")


def test_interfuser_loss_traffic_unweighted():
    assert_diagnosed(check.interfuser_loss(_total("tf_unweighted")), "wrong_values", "weight the three cross-entropies")


def test_interfuser_loss_traffic_mean():
    assert_diagnosed(check.interfuser_loss(_total("tf_mean")), "wrong_values", "not the mean of the three")


def test_interfuser_loss_traffic_weights_misplaced():
    assert_diagnosed(check.interfuser_loss(_total("tf_order")), "wrong_values", "wrong signals")


def test_interfuser_loss_cross_entropy_averaged_first():
    assert_diagnosed(check.interfuser_loss(_total("bce_mean")), "crashed", "reduction='none'")


def test_interfuser_loss_sigmoid_twice():
    assert_diagnosed(check.interfuser_loss(_total("double_sigmoid")), "wrong_values", "logits already")


def test_interfuser_loss_waypoints_summed():
    assert_diagnosed(check.interfuser_loss(_total("pt_sum")), "wrong_values", "not the sum over the waypoints")


def test_interfuser_loss_waypoints_squared():
    assert_diagnosed(check.interfuser_loss(_total("pt_mse")), "wrong_values", "not a squared error")


def test_interfuser_loss_rebuilt_from_a_number():
    assert_diagnosed(check.interfuser_loss(_total("item")), "wrong_values", "rebuilt from a number")


def test_interfuser_loss_item():
    assert_diagnosed(check.interfuser_loss(_total("float")), "wrong_type", ".item() or float()")


CASES = {
    "lesson05": {
        "gru_waypoints": (_waypoints_reference, [
            (_waypoints("list"), "wrong_type", "torch.stack"),
        ]),
        "density_map_loss": (losses.density_loss, []),
        "interfuser_loss": (_total_reference, []),
    },
}
