"""Lesson 06's checks (interfuser_lite.checks.lesson06) are tested like code.

Each check passes the reference, reports not attempted on the stub, and fails each
plausible wrong answer below with its intended outcome and message.
The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
Below them, one test per diagnosed mistake (the rows of docs/CHECKS.md): it feeds the check that
wrong answer and asserts the outcome and the mistake its "Likely mistake" line names.
"""
from __future__ import annotations

import math

import pytest
import torch
from check_diagnosis import assert_diagnosed as _likely  # the shared diagnosis assertion

from interfuser_lite.checks import lesson06
from interfuser_lite.model import INPUT_KEYS
from interfuser_lite.training import recipe
from interfuser_lite.training.losses import TARGET_KEYS, total_loss, waypoint_loss


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# ---------------------------------------------------------------- lr factor
def _lr_factor(kind):
    def lr_factor(step, total_steps, warmup_steps):
        lo = 0.01
        if (step < warmup_steps or (kind == "warmup_le" and step == warmup_steps)) and kind != "no_warmup":
            return step / warmup_steps if kind == "from_zero" else (step + 1) / warmup_steps
        start = 0 if kind in ("no_warmup", "cosine_from_zero") else warmup_steps
        progress = (step - start) / max(1, total_steps if kind == "over_total" else total_steps - start)
        if kind != "no_cap":
            progress = min(progress, 1.0)
        if kind == "to_zero":
            lo = 0.0
        if kind == "linear":
            return lo + (1 - lo) * (1 - progress)
        if kind == "not_halved":
            return lo + (1 - lo) * (1 + math.cos(math.pi * progress))
        if kind == "degrees":
            return lo + (1 - lo) * 0.5 * (1 + math.cos(180 * progress))
        return lo + (1 - lo) * 0.5 * (1 + math.cos(math.pi * progress))
    return lr_factor


# ---------------------------------------------------------------- train step
def _train_step(kind):
    def train_step(model, batch, optimizer, grad_clip):
        pred = model({k: batch[k] for k in INPUT_KEYS})
        targets = {k: batch[k] for k in TARGET_KEYS}
        loss, parts = total_loss(pred, targets)
        if kind == "waypoints_only":
            loss = waypoint_loss(pred["waypoints"], targets["waypoints"])
            parts["total"] = float(loss.detach())
        if kind not in ("no_zero_grad", "zero_after_backward", "zero_after_backward_keep"):
            optimizer.zero_grad()
        loss.backward()
        if kind in ("zero_after_backward", "zero_after_backward_keep"):
            optimizer.zero_grad(set_to_none=kind == "zero_after_backward")
        norm = None
        if kind == "clip_value":
            torch.nn.utils.clip_grad_value_(model.parameters(), grad_clip)
        elif kind not in ("no_clip", "clip_after_step"):
            norm = torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        if kind == "zero_before_step":
            optimizer.zero_grad(set_to_none=False)
        if kind != "no_step":
            optimizer.step()
        if kind == "zero_at_the_end":     # a correct order too: the next call starts from zero gradients
            optimizer.zero_grad()
        if kind == "clip_after_step":
            norm = torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        if norm is None:
            norm = torch.cat([p.grad.reshape(-1) for p in model.parameters() if p.grad is not None] or
                             [torch.zeros(1)]).norm()
        if kind == "post_clip_norm":
            norm = torch.cat([p.grad.reshape(-1) for p in model.parameters() if p.grad is not None]).norm()
        parts["grad_norm"] = float(norm)
        if kind == "tensor_loss":
            parts["total"] = loss
        if kind == "returns_loss":
            return float(loss.detach())
        return parts
    return train_step


# ---------------------------------------------------------------- parameter groups
def _groups(kind):
    def parameter_groups(model, lr, backbone_lr_ratio, weight_decay):
        groups = {}
        prefixes = ("camera_backbone.",) if kind == "camera_only" else ("camera_backbone.", "lidar_backbone.")
        for name, p in model.named_parameters():
            backbone = name.startswith(prefixes)
            decay = p.dim() >= 2 and "embedding" not in name and "query_position" not in name
            if kind == "bias_rule":
                decay = not name.endswith("bias") and "embedding" not in name and "query_position" not in name
            if kind == "decay_none":
                decay = False
            if kind == "decay_all":
                decay = True
            if kind == "decay_embeddings":
                decay = p.dim() >= 2
            groups.setdefault((backbone, decay), []).append(p)
        out = []
        for (backbone, decay), params in groups.items():
            if kind == "swapped":
                rate = lr * (1.0 if backbone else backbone_lr_ratio)
            elif kind == "same_lr":
                rate = lr
            elif kind == "divide_ratio":
                rate = lr / (backbone_lr_ratio if backbone else 1.0)
            else:
                rate = lr * (backbone_lr_ratio if backbone else 1.0)
            out.append({"params": params, "lr": rate, "weight_decay": weight_decay if decay else 0.0})
        if kind == "duplicate":
            out.append({"params": out[0]["params"][:1], "lr": lr, "weight_decay": 0.0})
        if kind == "forgot_no_decay":
            out = [g for g in out if g["weight_decay"] > 0]
        return out
    return parameter_groups


CASES = {
    "lr_factor": (recipe.lr_factor, [
        (_lr_factor("from_zero"), "wrong_values", "warm-up starts at 0"),
        (_lr_factor("no_warmup"), "wrong_values", "no warm-up"),
        (_lr_factor("cosine_from_zero"), "wrong_values", "where the warm-up ends"),
        (_lr_factor("to_zero"), "wrong_values", "decays to 0"),
        (_lr_factor("linear"), "wrong_values", "decays linearly"),
        (_lr_factor("no_cap"), "wrong_values", "cap the progress"),
    ]),
    "train_step": (recipe.train_step, [
        (_train_step("no_clip"), "wrong_values", "were not clipped"),
        (_train_step("clip_after_step"), "wrong_values", "Clip BEFORE"),
        (_train_step("no_zero_grad"), "wrong_values", "zero_grad"),
        (_train_step("no_step"), "wrong_values", "optimizer.step()"),
        (_train_step("clip_value"), "wrong_values", "clip_grad_value_"),
        (_train_step("post_clip_norm"), "wrong_values", "AFTER clipping"),
        (_train_step("waypoints_only"), "wrong_values", "all three terms"),
        (_train_step("tensor_loss"), "wrong_type", "Python float"),
        (_train_step("returns_loss"), "wrong_type", "should be a dict"),
    ]),
    "parameter_groups": (recipe.parameter_groups, [
        (_groups("swapped"), "wrong_values", "swapped"),
        (_groups("same_lr"), "wrong_values", "should get lr * backbone_lr_ratio"),
        (_groups("camera_only"), "wrong_values", "lidar_backbone are backbone parameters too"),
        (_groups("decay_all"), "wrong_values", "must skip biases"),
        (_groups("decay_embeddings"), "wrong_values", "embeddings and query positions are decayed"),
        (_groups("duplicate"), "wrong_values", "in two groups"),
        (_groups("forgot_no_decay"), "wrong_values", "in no group"),
    ]),
}


def test_the_train_step_check_is_fast_and_leaves_torch_settings_alone():
    import time

    torch.set_num_threads(2)
    start = time.perf_counter()
    assert lesson06.check.train_step(recipe.train_step).passed
    assert time.perf_counter() - start < 20.0
    assert torch.get_num_threads() == 2


# ---------------------------------------------------------------- lr_factor: each diagnosed mistake
def test_lr_factor_warmup_from_zero():
    _likely(lesson06.check.lr_factor(_lr_factor("from_zero")), "wrong_values", "warm-up starts at 0")


def test_lr_factor_no_warmup():
    _likely(lesson06.check.lr_factor(_lr_factor("no_warmup")), "wrong_values", "there is no warm-up")


def test_lr_factor_warmup_one_step_too_long():
    _likely(lesson06.check.lr_factor(_lr_factor("warmup_le")), "wrong_values", "one step too long")


def test_lr_factor_cosine_counted_from_step_zero():
    _likely(lesson06.check.lr_factor(_lr_factor("cosine_from_zero")), "wrong_values", "where the warm-up ends")


def test_lr_factor_progress_over_total_steps():
    _likely(lesson06.check.lr_factor(_lr_factor("over_total")), "wrong_values", "divides by total_steps")


def test_lr_factor_decays_to_zero():
    _likely(lesson06.check.lr_factor(_lr_factor("to_zero")), "wrong_values", "decays to 0")


def test_lr_factor_linear_decay():
    _likely(lesson06.check.lr_factor(_lr_factor("linear")), "wrong_values", "decays linearly")


def test_lr_factor_cosine_not_halved():
    _likely(lesson06.check.lr_factor(_lr_factor("not_halved")), "wrong_values", "so halve it")


def test_lr_factor_cosine_in_degrees():
    _likely(lesson06.check.lr_factor(_lr_factor("degrees")), "wrong_values", "reads 180 as radians")


def test_lr_factor_progress_not_capped():
    _likely(lesson06.check.lr_factor(_lr_factor("no_cap")), "wrong_values", "cap the progress")


# ---------------------------------------------------------------- train_step: each diagnosed mistake
def test_train_step_not_clipped():
    _likely(lesson06.check.train_step(_train_step("no_clip")), "wrong_values", "were not clipped")


def test_train_step_clip_after_step():
    _likely(lesson06.check.train_step(_train_step("clip_after_step")), "wrong_values", "Clip BEFORE")


def test_train_step_no_zero_grad():
    _likely(lesson06.check.train_step(_train_step("no_zero_grad")), "wrong_values", "no optimizer.zero_grad()")


def test_train_step_zero_grad_after_backward():
    for kind in ("zero_after_backward", "zero_after_backward_keep", "zero_before_step"):
        _likely(lesson06.check.train_step(_train_step(kind)), "wrong_values", "comes after loss.backward()")
    assert lesson06.check.train_step(_train_step("zero_at_the_end")).passed


def test_train_step_no_optimizer_step():
    _likely(lesson06.check.train_step(_train_step("no_step")), "wrong_values", "optimizer.step() is missing")


def test_train_step_clips_values_not_the_norm():
    _likely(lesson06.check.train_step(_train_step("clip_value")), "wrong_values", "clip_grad_value_")


def test_train_step_logs_the_clipped_norm():
    _likely(lesson06.check.train_step(_train_step("post_clip_norm")), "wrong_values", "AFTER clipping")


def test_train_step_loss_term_left_out():
    _likely(lesson06.check.train_step(_train_step("waypoints_only")), "wrong_values", "a term of the loss left out")


# ---------------------------------------------------------------- parameter_groups: each diagnosed mistake
def test_parameter_groups_rates_swapped():
    _likely(lesson06.check.parameter_groups(_groups("swapped")), "wrong_values", "swapped")


def test_parameter_groups_backbones_at_the_full_rate():
    _likely(lesson06.check.parameter_groups(_groups("same_lr")), "wrong_values", "keep the transformer's rate")


def test_parameter_groups_ratio_divides():
    _likely(lesson06.check.parameter_groups(_groups("divide_ratio")), "wrong_values", "the ratio multiplies")


def test_parameter_groups_one_backbone_forgotten():
    _likely(lesson06.check.parameter_groups(_groups("camera_only")), "wrong_values", "one backbone forgotten")


def test_parameter_groups_everything_decayed():
    _likely(lesson06.check.parameter_groups(_groups("decay_all")), "wrong_values", "every parameter is decayed")


def test_parameter_groups_nothing_decayed():
    _likely(lesson06.check.parameter_groups(_groups("decay_none")), "wrong_values", "nothing is decayed")


def test_parameter_groups_embeddings_decayed():
    _likely(lesson06.check.parameter_groups(_groups("decay_embeddings")), "wrong_values", "embeddings and query")


def test_parameter_groups_norm_weights_decayed():
    _likely(lesson06.check.parameter_groups(_groups("bias_rule")), "wrong_values", "norm layers' weights")


def test_parameter_groups_no_decay_group_left_out():
    _likely(lesson06.check.parameter_groups(_groups("forgot_no_decay")), "wrong_values", "no-decay group")
