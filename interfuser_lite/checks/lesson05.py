"""Checks for lesson 05, heads and losses.

References: `interfuser_lite.model.heads.WaypointHead` (the GRU that accumulates
displacements from the goal point) and `interfuser_lite.training.losses` (`density_loss`, the
balanced density-map loss, and `total_loss` with the paper's weights).

    from interfuser_lite.checks.lesson05 import check, hint, solution
    check.gru_waypoints(gru_waypoints)
"""
from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F

from interfuser_lite.checks._core import CheckFailure, Diagnosis, Lesson, call, crash_diagnoses, expect
from interfuser_lite.checks._torch import expect_tensor, seeded
from interfuser_lite.model.heads import WaypointHead
from interfuser_lite.training import losses

lesson = Lesson(5)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

WAYPOINT_ATOL = 1e-4   # [m] float32 GRU over 10 steps
LOSS_RTOL = 1e-5       # relative, for the losses (sums over a few thousand cells)


def expect_scalar(got, want: torch.Tensor, what: str, *, rtol: float = LOSS_RTOL,
                  diagnoses: list[tuple[str, torch.Tensor | None]] = ()) -> None:
    """The learner's 0-d tensor equals `want` within rtol; diagnoses are (message, variant value) pairs."""
    if not torch.is_tensor(got):
        extra = ("\nLikely mistake: .item() or float() turned the loss into a Python number: keep the tensor, "
                 "training needs its gradient.") if isinstance(got, (float, int)) else ""
        raise CheckFailure("wrong_type", f"{what} should be a torch tensor, got {type(got).__name__}.{extra}")
    if got.dim() != 0:
        raise CheckFailure("wrong_shape", f"{what} should be a scalar tensor (shape ()), got shape {tuple(got.shape)}."
                                          f"\nLikely mistake: a reduction is missing: the loss is one number for "
                                          f"the whole batch (.mean() or .sum() over what is left).")
    value, target = float(got.detach()), float(want)
    if value != value or abs(value) == float("inf"):
        msg = next((m for m, v in diagnoses if v is not None and not torch.isfinite(v)), None)
        raise CheckFailure("wrong_values", f"{what} is {value} where a finite value belongs (a division by zero?)."
                           + (f"\nLikely mistake: {msg}" if msg else ""))
    tol = rtol * max(1.0, abs(target))
    if abs(value - target) > tol:
        msg = next((m for m, v in diagnoses if v is not None and torch.isfinite(v)
                    and abs(float(v) - value) <= tol), None)
        raise CheckFailure("wrong_values", f"{what} is {value:.6g}, which is off by more than the tolerance "
                                           f"(relative {rtol:g})." + (f"\nLikely mistake: {msg}" if msg else ""))


# ---------------------------------------------------------------- task 1
def _waypoint_variant(head: WaypointHead, queries, goal, kind: str) -> torch.Tensor:
    g = goal if kind == "goal_unscaled" else goal / head.goal_scale_m
    h0 = head.goal_embedding(g).unsqueeze(0)
    out, _ = head.gru(queries) if kind == "no_h0" else head.gru(queries, h0)
    disp = head.to_displacement(out)  # (B, L, 2)
    if kind == "absolute":
        return disp
    if kind == "wrong_axis":
        return disp.cumsum(dim=2)
    if kind == "from_origin":  # waypoint t = sum of the displacements before t
        return torch.cat([torch.zeros_like(disp[:, :1]), disp.cumsum(1)[:, :-1]], 1)
    return disp.cumsum(1)


WAYPOINT_MISTAKES = {
    "absolute": "these are the displacements themselves: the head predicts each step's displacement, and the "
                "waypoints are their running sum (torch.cumsum over the waypoints).",
    "wrong_axis": "the running sum is over the wrong axis: accumulate over the L waypoints (dim 1), not over x/y.",
    "from_origin": "off by one step: waypoint t includes displacement t (waypoint 1 = d1, 2 = d1 + d2, ...); the "
                   "ego origin itself is not a waypoint.",
    "goal_unscaled": "divide the goal by head.goal_scale_m before its embedding: goals are ~50 m away, and an "
                     "unscaled h0 saturates the GRU's gates.",
    "no_h0": "the goal point is ignored: h0 = head.goal_embedding(goal / head.goal_scale_m).unsqueeze(0) must start "
             "the GRU, or the car cannot know where to turn.",
}


@lesson.exercise(
    "gru_waypoints", task=1,
    hints=[
        "h0 = head.goal_embedding(goal / head.goal_scale_m) is (B, hidden); nn.GRU wants (num_layers, B, hidden): "
        ".unsqueeze(0).",
        "out, _ = head.gru(queries, h0) is (B, L, hidden) (batch_first); head.to_displacement(out) is (B, L, 2), "
        "one displacement [m] per step.",
        "The waypoints are the running sum of the displacements over the L steps: torch.cumsum(disp, dim=1).",
    ],
    success="The GRU walks the path one step at a time from the ego, knowing the goal: small, smooth per-step "
            "displacements are easier to predict than ten absolute points, and the accumulation keeps the "
            "waypoints a connected path.",
    reference=WaypointHead.forward,
)
def _check_waypoints(fn):
    for seed, (B, L, D, hidden) in enumerate(((2, 10, 96, 64), (3, 6, 16, 8), (1, 4, 8, 4))):
        with seeded(30 + seed):
            head = WaypointHead(D, hidden)
            with torch.no_grad():  # a trained-looking head: goal and queries both matter
                head.goal_embedding.weight.mul_(3.0)
            queries = torch.randn(B, L, D)
            goal = torch.stack([torch.empty(B).uniform_(5, 80), torch.empty(B).uniform_(-60, 60)], 1)  # [m] ego
        what = f"gru_waypoints(queries {tuple(queries.shape)}, goal {tuple(goal.shape)}, head)"
        with crash_diagnoses((r"hx should also be 3-D",
                              "nn.GRU wants h0 as (num_layers, B, hidden): add the layer axis with .unsqueeze(0).")):
            got = call(fn, queries.clone(), goal.clone(), head, what=what)
        with torch.no_grad():
            want = head(queries, goal)
            diagnoses = [Diagnosis(msg, variant=_waypoint_variant(head, queries, goal, kind), atol=WAYPOINT_ATOL)
                         for kind, msg in WAYPOINT_MISTAKES.items()]
        expect_tensor(got, want, what, atol=WAYPOINT_ATOL, axes=("batch", "waypoint", "x/y"), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
def _density_case(seed: int, B: int, objects: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """A seeded (prediction, target) pair of (B, 20, 20, 7) maps; target map b has objects[b] soft blobs."""
    g = torch.Generator().manual_seed(seed)
    target = torch.zeros(B, 20, 20, 7)
    for b, n in enumerate(objects):
        for _ in range(n):
            i, j = (int(x) for x in torch.randint(1, 19, (2,), generator=g))
            target[b, i - 1:i + 2, j:j + 2, 0] = torch.rand(3, 2, generator=g) * 0.7 + 0.3  # soft, in (0.3, 1)
            target[b, i - 1:i + 2, j:j + 2, 1:] = torch.randn(3, 2, 6, generator=g)
    pred = torch.cat([torch.rand(B, 20, 20, 1, generator=g), torch.randn(B, 20, 20, 6, generator=g)], -1)
    return pred, target


def _density_variant(pred, target, kind: str) -> torch.Tensor:
    err = (pred[..., 0] - target[..., 0]).abs()
    if kind == "squared":
        err = err ** 2
    pos = target[..., 0] > (0.5 if kind == "pos_half" else 0.0)
    neg = ~pos
    meta_err = (pred[..., 1:] - target[..., 1:]).abs() ** (2 if kind == "squared" else 1)
    meta_err = meta_err.mean(-1) if kind == "meta_mean" else meta_err.sum(-1)
    if kind == "per_map":  # the loss of each map on its own, then the batch mean
        return torch.stack([losses.density_loss(pred[b:b + 1], target[b:b + 1]) for b in range(len(pred))]).mean()
    if kind == "plain_mean":
        prob = err.mean()
    elif kind == "no_clamp":
        prob = 0.5 * (err[neg].mean() + err[pos].mean())
    elif kind == "occupied_only":
        prob = err[pos].sum() / pos.sum().clamp(min=1)
    elif kind == "no_half":
        prob = err[neg].sum() / neg.sum().clamp(min=1) + err[pos].sum() / pos.sum().clamp(min=1)
    else:
        prob = 0.5 * (err[neg].sum() / neg.sum().clamp(min=1) + err[pos].sum() / pos.sum().clamp(min=1))
    if kind == "no_meta":
        return prob
    if kind == "meta_all":
        return prob + meta_err.mean()
    if kind == "no_clamp":
        return prob + meta_err[pos].mean()
    return prob + meta_err[pos].sum() / pos.sum().clamp(min=1)


DENSITY_MISTAKES = {
    "plain_mean": "that is a plain mean over all 400 cells: with a handful of occupied cells, predicting 'empty "
                  "everywhere' then costs almost nothing. Average the error over the empty cells and over the "
                  "occupied cells separately, then take the mean of the two.",
    "no_meta": "the meta channels (1-6: offsets, heading, extents, speed) are missing: add their L1 error over the "
               "occupied cells.",
    "meta_all": "the meta channels are averaged over all cells: an empty cell has no object, so its offsets and "
                "extents mean nothing - average over the occupied cells only.",
    "meta_mean": "sum the six meta errors of a cell (then average over the occupied cells), do not average them.",
    "pos_half": "a cell is occupied when its target probability is > 0, not > 0.5: the labels are soft "
                "(sqrt(0.5 / d)), and every covered cell counts.",
    "per_map": "pool the cells of the whole batch before dividing (every occupied cell weighs the same), rather "
               "than averaging map by map.",
    "no_clamp": "a batch with no occupied cell gives 0 / 0: divide by count.clamp(min=1) (an empty sum is 0).",
    "squared": "L_map is an L1 loss: the absolute error |pred - target|, not its square.",
    "occupied_only": "the empty cells are missing from L_prob: it is the mean of TWO averages, over the empty "
                     "cells and over the occupied ones (a model that says 'object everywhere' must pay).",
    "no_half": "L_prob is the MEAN of the two averages, 0.5 * (empty + occupied), not their sum.",
}


@lesson.exercise(
    "density_map_loss", task=2,
    hints=[
        "err = (pred[..., 0] - target[..., 0]).abs() is (B, 20, 20); pos = target[..., 0] > 0 marks the "
        "occupied cells, neg = ~pos the empty ones.",
        "L_prob = 0.5 * (err[neg].sum() / neg.sum() + err[pos].sum() / pos.sum()), each count .clamp(min=1) so "
        "that a batch without objects gives 0, not NaN.",
        "L_meta = (pred[..., 1:] - target[..., 1:]).abs().sum(-1)[pos].sum() / pos.sum().clamp(min=1); return "
        "L_prob + L_meta.",
    ],
    success="Empty and occupied cells now pull equally on the map, however few the objects - otherwise the "
            "easiest way down for the model is to never see a car.",
    reference=losses.density_loss,
)
def _check_density(fn):
    cases = [(0, 2, (3, 1)), (1, 4, (0, 5, 1, 2)), (2, 1, (8,)), (3, 2, (0, 0))]  # the last: no object at all
    for seed, B, objects in cases:
        pred, target = _density_case(seed, B, objects)
        what = f"density_map_loss(pred, target) on {B} maps with {sum(objects)} objects"
        got = call(fn, pred.clone(), target.clone(), what=what)
        diagnoses = [(msg, _density_variant(pred, target, kind)) for kind, msg in DENSITY_MISTAKES.items()]
        expect_scalar(got, losses.density_loss(pred, target), what, diagnoses=diagnoses)


# ---------------------------------------------------------------- task 3
def _loss_case(seed: int, B: int = 4) -> tuple[dict, dict]:
    """Seeded prediction and target dicts as the model and the data set give them."""
    pred_density, target_density = _density_case(seed, B, tuple(range(1, B + 1)))
    g = torch.Generator().manual_seed(100 + seed)
    target = {"waypoints": torch.cumsum(torch.rand(B, 10, 2, generator=g) * torch.tensor([2.0, 0.4]), 1),
              "density": target_density, "traffic": (torch.rand(B, 3, generator=g) > 0.5).float()}
    pred = {"waypoints": target["waypoints"] + torch.randn(B, 10, 2, generator=g),
            "density": pred_density, "traffic": 3 * torch.randn(B, 3, generator=g)}
    return pred, target


def _total_variant(pred, target, kind: str, inner_weights: tuple[float, float, float] = (0.2, 0.01, 0.1)
                   ) -> torch.Tensor:
    """The total loss as a known mistake computes it; inner_weights: L_tf's weights of (light, stop, junction)."""
    wp = pred["waypoints"] - target["waypoints"]
    l_pt = {"pt_sum": wp.abs().sum((1, 2)).mean(), "pt_mse": (wp ** 2).mean()}.get(kind, wp.abs().mean())
    l_map = losses.density_loss(pred["density"], target["density"])
    logits = torch.sigmoid(pred["traffic"]) if kind == "double_sigmoid" else pred["traffic"]
    bce = F.binary_cross_entropy_with_logits(logits, target["traffic"], reduction="none").mean(0)  # (3,)
    inner = torch.tensor([1.0, 1.0, 1.0] if kind in ("tf_unweighted", "all_ones") else list(inner_weights))
    l_tf = (inner * bce).sum() if kind != "tf_mean" else bce.mean()
    outer = {"all_ones": (1.0, 1.0, 1.0), "outer_ones": (1.0, 1.0, 1.0), "swapped": (1.0, 0.4, 0.4),
             "no_pt": (0.0, 0.4, 1.0), "no_map": (0.4, 0.0, 1.0), "no_tf": (0.4, 0.4, 0.0)}.get(
        kind, (0.4, 0.4, 1.0))  # (pt, map, tf)
    return outer[0] * l_pt + outer[1] * l_map + outer[2] * l_tf


TOTAL_MISTAKES = {
    "outer_ones": "the three terms are not weighted: L = 0.4 L_pt + 0.4 L_map + 1.0 L_tf (paper appendix A).",
    "all_ones": "no weights at all: L = 0.4 L_pt + 0.4 L_map + 1.0 L_tf, and inside L_tf 0.2 light + 0.01 stop "
                "+ 0.1 junction.",
    "swapped": "the weights are on the wrong terms: 0.4 for the waypoints, 0.4 for the map, 1.0 for traffic.",
    "tf_unweighted": "inside L_tf, weight the three cross-entropies: 0.2 light + 0.01 stop sign + 0.1 junction.",
    "tf_mean": "L_tf is a weighted sum, 0.2 light + 0.01 stop + 0.1 junction, not the mean of the three.",
    "double_sigmoid": "pred['traffic'] are logits already: F.binary_cross_entropy_with_logits applies the sigmoid "
                      "itself (or use F.binary_cross_entropy on torch.sigmoid(logits), not both).",
    "pt_sum": "L_pt is the mean absolute error over all 2L waypoint numbers (losses.waypoint_loss's default), "
              "not the sum over the waypoints.",
    "pt_mse": "L_pt is an L1 loss (mean absolute error), not a squared error.",
    "no_pt": "the waypoint term is missing: L = 0.4 L_pt + 0.4 L_map + 1.0 L_tf has three terms.",
    "no_map": "the density-map term is missing: L = 0.4 L_pt + 0.4 L_map + 1.0 L_tf has three terms.",
    "no_tf": "the traffic term is missing: L = 0.4 L_pt + 0.4 L_map + 1.0 L_tf has three terms.",
}
TF_ORDER_MISTAKE = ("the traffic weights sit on the wrong signals: target['traffic'] columns are (light, stop sign, "
                    "junction), so 0.2 bce[0] + 0.01 bce[1] + 0.1 bce[2].")


@lesson.exercise(
    "interfuser_loss", task=3,
    hints=[
        "Three terms: l_pt = losses.waypoint_loss(pred['waypoints'], target['waypoints']); l_map = your "
        "density_map_loss (or losses.density_loss); l_tf from pred['traffic'] (logits) and target['traffic'].",
        "bce = F.binary_cross_entropy_with_logits(pred['traffic'], target['traffic'], reduction='none').mean(0) "
        "gives the three cross-entropies (light, stop, junction); l_tf = 0.2 bce[0] + 0.01 bce[1] + 0.1 bce[2].",
        "return 0.4 * l_pt + 0.4 * l_map + 1.0 * l_tf, a 0-d tensor (no .item(): training needs the gradient).",
    ],
    success="One number now ranks a prediction on all three tasks at once; the weights decide how the model "
            "trades a metre of waypoint error against a missed red light.",
    reference=losses.total_loss,
)
def _check_total(fn):
    for seed in (0, 1, 2):
        pred, target = _loss_case(seed)
        what = "interfuser_loss(pred, target)"
        with crash_diagnoses((r"invalid index of a 0-dim tensor",
                              "the cross-entropy was averaged into one number before it was weighted: "
                              "reduction='none', then .mean(0), keeps one per signal (light, stop, junction).")):
            got = call(fn, {k: v.clone() for k, v in pred.items()}, {k: v.clone() for k, v in target.items()},
                       what=what)
        diagnoses = [(msg, _total_variant(pred, target, kind)) for kind, msg in TOTAL_MISTAKES.items()]
        diagnoses += [(TF_ORDER_MISTAKE, _total_variant(pred, target, "tf_order", weights))
                      for weights in itertools.permutations((0.2, 0.01, 0.1)) if weights != (0.2, 0.01, 0.1)]
        expect_scalar(got, losses.total_loss(pred, target)[0], what, diagnoses=diagnoses)
    # Invariant: the loss is differentiable in the prediction (it is what training minimises).
    pred, target = _loss_case(3)
    pred = {k: v.clone().requires_grad_(True) for k, v in pred.items()}
    got = call(fn, pred, target, what=what)
    expect(torch.is_tensor(got) and got.requires_grad, "wrong_values",
           "the loss has no gradient with respect to the prediction, so training could not move the model.\n"
           "Likely mistake: the loss was rebuilt from a number: keep it a tensor computed from pred (no .item(), "
           ".detach() or torch.tensor(...) of a number).")
    grads = torch.autograd.grad(got, [pred["waypoints"], pred["density"], pred["traffic"]], allow_unused=True)
    expect(all(g is not None and float(g.abs().sum()) > 0 for g in grads), "wrong_values",
           "the loss must depend on all three predictions (waypoints, density, traffic).")
