"""Lesson 05's checks are tested like code: each passes the reference, reports not attempted on
the stub, and fails each plausible wrong answer below with its intended outcome and message.

CASES has the layout of tests/test_checks.py's CASES: {module: {exercise: (reference, [(wrong
answer, outcome, phrase of the message)])}}.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from interfuser_lite import losses

torch.set_num_threads(1)


# ---------------------------------------------------------------- wrong answers a learner may write
def _waypoints_reference(queries, goal, head):
    return head(queries, goal)


def _waypoints(kind):
    def fn(queries, goal, head):
        g = goal if kind == "goal_unscaled" else goal / head.goal_scale_m
        h0 = head.goal_embedding(g).unsqueeze(0)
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
        err = (pred[..., 0] - target[..., 0]).abs()
        pos = target[..., 0] > (0.5 if kind == "pos_half" else 0)
        neg = ~pos
        if kind == "plain_mean":
            l_prob = err.mean()
        elif kind == "no_clamp":
            l_prob = 0.5 * (err[neg].mean() + err[pos].mean())
        else:
            l_prob = 0.5 * (err[neg].sum() / neg.sum().clamp(min=1) + err[pos].sum() / pos.sum().clamp(min=1))
        meta = (pred[..., 1:] - target[..., 1:]).abs()
        meta = meta.mean(-1) if kind == "meta_mean" else meta.sum(-1)
        if kind == "no_meta":
            return l_prob
        if kind == "meta_all":
            return l_prob + meta.mean()
        if kind == "no_clamp":
            return l_prob + meta[pos].mean()
        if kind == "item":
            return float(l_prob + meta[pos].sum() / pos.sum().clamp(min=1))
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
        logits = torch.sigmoid(pred["traffic"]) if kind == "double_sigmoid" else pred["traffic"]
        bce = F.binary_cross_entropy_with_logits(logits, target["traffic"], reduction="none").mean(0)
        l_tf = bce.mean() if kind == "tf_mean" else (
            bce.sum() if kind == "tf_unweighted" else 0.2 * bce[0] + 0.01 * bce[1] + 0.1 * bce[2])
        if kind == "outer_ones":
            return l_pt + l_map + l_tf
        if kind == "swapped":
            return 1.0 * l_pt + 0.4 * l_map + 0.4 * l_tf
        if kind == "item":
            return torch.tensor((0.4 * l_pt + 0.4 * l_map + l_tf).item())
        if kind == "float":
            return (0.4 * l_pt + 0.4 * l_map + l_tf).item()
        return 0.4 * l_pt + 0.4 * l_map + 1.0 * l_tf
    return fn


def _total_reference(pred, target):
    return losses.total_loss(pred, target)[0]


CASES = {
    "lesson05": {
        "gru_waypoints": (_waypoints_reference, [
            (_waypoints("absolute"), "wrong_values", "displacements themselves"),
            (_waypoints("wrong_axis"), "wrong_values", "wrong axis"),
            (_waypoints("from_origin"), "wrong_values", "off by one step"),
            (_waypoints("goal_unscaled"), "wrong_values", "goal_scale_m"),
            (_waypoints("no_h0"), "wrong_values", "goal point is ignored"),
            (_waypoints("list"), "wrong_type", "torch.stack"),
        ]),
        "density_map_loss": (losses.density_loss, [
            (_density("plain_mean"), "wrong_values", "plain mean over all 400 cells"),
            (_density("no_meta"), "wrong_values", "meta channels (1-6"),
            (_density("meta_all"), "wrong_values", "occupied cells only"),
            (_density("meta_mean"), "wrong_values", "sum the six meta errors"),
            (_density("pos_half"), "wrong_values", "not > 0.5"),
            (_density("per_map"), "wrong_values", "pool the cells of the whole batch"),
            (_density("no_clamp"), "wrong_values", "clamp(min=1)"),
            (_density("item"), "wrong_type", "gradient"),
        ]),
        "interfuser_loss": (_total_reference, [
            (_total("outer_ones"), "wrong_values", "not weighted"),
            (_total("swapped"), "wrong_values", "wrong terms"),
            (_total("tf_unweighted"), "wrong_values", "weight the three cross-entropies"),
            (_total("tf_mean"), "wrong_values", "not the mean of the three"),
            (_total("double_sigmoid"), "wrong_values", "logits already"),
            (_total("pt_sum"), "wrong_values", "not the sum over the waypoints"),
            (_total("item"), "wrong_values", "no gradient"),
            (_total("float"), "wrong_type", ".item()"),
        ]),
    },
}
