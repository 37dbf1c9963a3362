"""Checks for lesson 06, training InterFuserLite (reference: `interfuser_lite.training.recipe`).

    from interfuser_lite.checks.lesson06 import check, hint, solution
    check.lr_factor(lr_factor)

The optimisation checks build a tiny InterFuserLite (a few thousand parameters, same
modules and parameter names as the `lite` preset) and a seeded synthetic batch, so they
run in a second and never train a real model.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from interfuser_lite.checks._core import CheckFailure, Diagnosis, Lesson, call, expect, expect_array, expect_type
from interfuser_lite.checks._torch import seeded
from interfuser_lite.model import PRESETS, InterFuserLite
from interfuser_lite.training import recipe

lesson = Lesson(6)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

# The lite preset made tiny: every kind of module (both backbones, encoder, decoder, the three heads) and the
# same parameter names, 61k parameters instead of 925k.
TINY = PRESETS["lite"].replace(lite_widths=(8, 16, 16), lite_stem=8, d_model=32, n_heads=2, n_encoder_layers=1,
                               n_decoder_layers=1, ffn_dim=64, density_hidden=32, gru_hidden=16)
STEP_LR = 3e-3          # transformer learning rate of the train_step check (backbones 0.4x)
STEP_CLIP = 0.5         # [gradient norm] small enough that every step of the check is clipped
STEPS = 4               # optimizer steps on one fixed batch


def tiny_model(seed: int = 0) -> InterFuserLite:
    with seeded(seed):
        return InterFuserLite(TINY)


def tiny_batch(seed: int = 0, B: int = 2) -> dict[str, torch.Tensor]:
    """A seeded synthetic batch with the data set's keys and shapes (normalised images, a few objects)."""
    g = torch.Generator().manual_seed(seed)
    density = torch.zeros(B, 20, 20, 7)
    for b in range(B):
        for _ in range(3):                                        # three 2 x 3-cell "objects" per map
            i, j = int(torch.randint(0, 18, (1,), generator=g)), int(torch.randint(0, 17, (1,), generator=g))
            density[b, i:i + 2, j:j + 3, 0] = 0.5 + 0.5 * torch.rand(2, 3, generator=g)
            density[b, i:i + 2, j:j + 3, 1:] = torch.randn(6, generator=g) * 0.5
    batch = {
        "front": torch.randn(B, 3, 112, 112, generator=g), "left": torch.randn(B, 3, 64, 64, generator=g),
        "right": torch.randn(B, 3, 64, 64, generator=g), "focus": torch.randn(B, 3, 64, 64, generator=g),
        "lidar": torch.rand(B, 3, 112, 112, generator=g), "goal": torch.randn(B, 2, generator=g) * 20,
        "speed": torch.rand(B, generator=g) * 5,
        "waypoints": torch.cumsum(torch.rand(B, 10, 2, generator=g) * torch.tensor([2.0, 0.2]), dim=1),
        "density": density, "traffic": (torch.rand(B, 3, generator=g) > 0.5).float(),
    }
    batch["goal_next"] = batch["goal"] * 2   # an INPUT_KEYS entry; derived, so the draws above stay as they were
    return batch


# ---------------------------------------------------------------- task 3
def _factor_with(step, total, warmup, kind):
    """lr factor as a known variant computes it (for diagnoses only)."""
    lo = recipe.MIN_LR_FRACTION
    if kind == "warmup_from_zero" and step < warmup:
        return step / warmup
    if kind == "no_warmup":
        warmup = 0
    if step < warmup or (kind == "warmup_one_step_long" and step == warmup):
        return (step + 1) / warmup
    if kind == "progress_from_zero":
        progress = min(1.0, step / max(1, total))
    elif kind == "progress_over_total":
        progress = min(1.0, (step - warmup) / max(1, total))
    else:
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
    if kind == "linear":
        return lo + (1 - lo) * (1 - progress)
    if kind == "no_floor":
        lo = 0.0
    if kind == "no_half":
        return lo + (1 - lo) * (1 + math.cos(math.pi * progress))
    if kind == "degrees":
        return lo + (1 - lo) * 0.5 * (1 + math.cos(180.0 * progress))
    return lo + (1 - lo) * 0.5 * (1 + math.cos(math.pi * progress))


@lesson.exercise(
    "lr_factor", task=3,
    hints=[
        "Two cases. During warm-up (step < warmup_steps) the factor climbs linearly and reaches 1 at the last "
        "warm-up step: (step + 1) / warmup_steps.",
        "After it, progress = (step - warmup_steps) / (total_steps - warmup_steps), capped at 1, runs from 0 to 1 "
        "over the rest of the run.",
        "The cosine goes from 1 down to MIN_LR_FRACTION (0.01), not to 0: "
        "MIN_LR_FRACTION + (1 - MIN_LR_FRACTION) * 0.5 * (1 + cos(pi * progress)).",
    ],
    success="This is the schedule of the paper's appendix C (5 warm-up epochs of 35, then a cosine): a gentle "
            "start while AdamW's moment estimates are still poor, a long high plateau, and a slow landing.",
    reference=recipe.lr_factor,
)
def _check_lr_factor(fn):
    for total, warmup in ((100, 14), (35, 5), (7, 1), (1000, 143), (10, 3)):
        steps = list(range(total)) + [total, total + 5]             # past the end: the factor stays at the floor
        what = f"lr_factor(step, total_steps={total}, warmup_steps={warmup}) for step = 0..{total + 5}"
        got = np.array([call(fn, s, total, warmup, what=f"lr_factor({s}, {total}, {warmup})") for s in steps],
                       dtype=object)
        for value, s in zip(got, steps):
            if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool):
                expect_type(value, float, f"lr_factor({s}, {total}, {warmup})", "Return one number (a float).")
        got = got.astype(np.float64)
        want = np.array([recipe.lr_factor(s, total, warmup) for s in steps])
        variant = {k: np.array([_factor_with(s, total, warmup, k) for s in steps])
                   for k in ("warmup_from_zero", "no_warmup", "progress_from_zero", "linear", "no_floor", "no_half",
                             "warmup_one_step_long", "progress_over_total", "degrees")}
        diagnoses = [
            Diagnosis("your warm-up starts at 0: the first step would not move the weights at all. Step 0 gets "
                      "1 / warmup_steps, the last warm-up step 1: (step + 1) / warmup_steps.",
                      variant=variant["warmup_from_zero"]),
            Diagnosis("there is no warm-up: the factor should climb linearly over the first warmup_steps steps.",
                      variant=variant["no_warmup"]),
            Diagnosis("your cosine starts counting at step 0; it should start where the warm-up ends: "
                      "progress = (step - warmup_steps) / (total_steps - warmup_steps).",
                      variant=variant["progress_from_zero"]),
            Diagnosis("after the warm-up the factor decays linearly; the schedule is a cosine: "
                      "0.5 * (1 + cos(pi * progress)).", variant=variant["linear"]),
            Diagnosis("your cosine decays to 0; it ends at MIN_LR_FRACTION = 0.01 of the peak: "
                      "MIN_LR_FRACTION + (1 - MIN_LR_FRACTION) * 0.5 * (1 + cos(pi * progress)).",
                      variant=variant["no_floor"]),
            Diagnosis("your factor reaches 2: 1 + cos(pi * progress) runs from 2 to 0, so halve it.",
                      variant=variant["no_half"]),
            Diagnosis("the warm-up lasts one step too long (step <= warmup_steps?): at step = warmup_steps the "
                      "factor goes above 1. The warm-up is step < warmup_steps; the cosine starts at 1 right after.",
                      variant=variant["warmup_one_step_long"]),
            Diagnosis("your cosine divides by total_steps; its progress runs over the steps after the warm-up: "
                      "(step - warmup_steps) / (total_steps - warmup_steps), so it reaches the floor at the last step.",
                      variant=variant["progress_over_total"]),
            Diagnosis("cos(180 * progress) reads 180 as radians: math.cos and np.cos take radians, so half a "
                      "period is cos(pi * progress).", variant=variant["degrees"]),
            Diagnosis("past the last step the factor must stay at the floor (cap the progress at 1), not rise again.",
                      predicate=lambda g: np.allclose(g[:total], want[:total], atol=1e-9)),
        ]
        expect_array(got, want, what, atol=1e-9, axes=("step",), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
ZERO_AFTER_BACKWARD = ("optimizer.zero_grad() comes after loss.backward(): it wipes the gradients before the step can "
                       "use them. Zero first, then backward, clip and step.")


def _flat(model) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in model.parameters()])


def _grad_norm(model) -> float:
    grads = [p.grad.detach().reshape(-1) for p in model.parameters() if p.grad is not None]
    return float(torch.cat(grads).norm()) if grads else 0.0


def _run_steps(step_fn, what: str):
    """STEPS calls of step_fn on a fresh tiny model and one fixed batch.

    Returns (model, [returned parts], [parameters after each step], [grad norm after each call]).
    The reference runs through `call` too, so both run in the same kind of thread with the same
    torch settings and their numbers compare bitwise.
    """
    model = tiny_model()
    optimizer = torch.optim.AdamW(recipe.parameter_groups(model, STEP_LR, 0.4, 0.05))
    batch = tiny_batch()
    parts, params, grads = [], [_flat(model)], []
    for k in range(STEPS):
        out = call(step_fn, model, batch, optimizer, STEP_CLIP, what=f"{what}, call {k + 1}")
        parts.append(out)
        params.append(_flat(model))
        grads.append(_grad_norm(model))
    return model, parts, params, grads


@lesson.exercise(
    "train_step", task=2,
    hints=[
        "Forward and loss: pred = model({k: batch[k] for k in INPUT_KEYS}); loss, parts = total_loss(pred, "
        "{k: batch[k] for k in TARGET_KEYS}).",
        "Then, in this order: optimizer.zero_grad() (PyTorch ADDS new gradients to old ones), loss.backward(), "
        "grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip), optimizer.step().",
        "clip_grad_norm_ returns the norm BEFORE clipping - that is the number worth logging. Put it in the dict: "
        "parts['grad_norm'] = float(grad_norm); return parts.",
    ],
    success="That is one step of the paper's recipe: forward, the three-term loss, backward, the gradient norm "
            "clipped at 10 so one bad batch cannot throw the weights far, and an AdamW update.",
    reference=recipe.train_step,
)
def _check_train_step(fn):
    what = f"train_step(model, batch, optimizer, grad_clip={STEP_CLIP})"
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)      # bitwise-comparable runs (and fast on a small model)
    try:
        _, ref_parts, ref_params, _ = _run_steps(recipe.train_step, "the reference train_step")
        model, parts, params, grads = _run_steps(fn, what)
    finally:
        torch.set_num_threads(torch_threads)
    for k, out in enumerate(parts):
        expect_type(out, dict, f"{what} (call {k + 1})", "Return the dict of loss parts from total_loss, with "
                                                         "'grad_norm' added.")
        for key in ("total", "grad_norm"):
            expect(key in out, "wrong_type", f"{what} returned a dict without {key!r}; it has {sorted(out)}. "
                                             f"Return total_loss's parts with parts['grad_norm'] added.")
            expect(isinstance(out[key], (float, int)) and not isinstance(out[key], bool), "wrong_type",
                   f"{what}: parts[{key!r}] should be a Python float (float(...)), got {type(out[key]).__name__}.")
    ref_loss0 = ref_parts[0]["total"]
    expect(math.isclose(parts[0]["total"], ref_loss0, rel_tol=1e-4, abs_tol=1e-6), "wrong_values",
           f"{what}: the first call's loss is {parts[0]['total']:.5g}, not the total loss of the model's prediction on "
           "this batch.\nLikely mistake: a term of the loss left out, or a sum of your own: use "
           "losses.total_loss(pred, targets) - all three terms with the paper's weights.")
    moved = [float((params[k + 1] - params[k]).abs().max()) for k in range(STEPS)]
    if max(moved) == 0:
        why = (ZERO_AFTER_BACKWARD if grads[-1] == 0 else
               "optimizer.step() is missing: backward() only computes the gradients, the step applies them.")
        raise CheckFailure("wrong_values", f"{what}: the weights never change.\nLikely mistake: {why}")
    if grads[0] > STEP_CLIP * 1.001:
        entries = max(float(p.grad.abs().max()) for p in model.parameters() if p.grad is not None)
        why = ("clip_grad_value_ clips each entry at grad_clip; the recipe clips the NORM of all gradients together "
               "(torch.nn.utils.clip_grad_norm_)." if entries <= STEP_CLIP * 1.001 else
               "the gradients were not clipped: call torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip) "
               "after backward().")
        raise CheckFailure("wrong_values", f"{what}: after your step the gradient norm is {grads[0]:.3g} > grad_clip "
                                           f"= {STEP_CLIP}.\nLikely mistake: {why}")
    ref_norm0 = ref_parts[0]["grad_norm"]
    expect(parts[0]["grad_norm"] != 0 or ref_norm0 == 0, "wrong_values",
           f"{what}: parts['grad_norm'] is 0.\nLikely mistake: {ZERO_AFTER_BACKWARD}")
    if math.isclose(parts[0]["grad_norm"], min(ref_norm0, STEP_CLIP), rel_tol=1e-4) and ref_norm0 > STEP_CLIP * 1.01:
        raise CheckFailure("wrong_values", f"{what}: parts['grad_norm'] is {parts[0]['grad_norm']:.4g}, at most "
                                           "grad_clip.\nLikely mistake: you log the norm AFTER clipping; log the norm "
                                           "clip_grad_norm_ returns (the one before).")
    expect(math.isclose(parts[0]["grad_norm"], ref_norm0, rel_tol=1e-3), "wrong_values",
           f"{what}: parts['grad_norm'] of the first call is {parts[0]['grad_norm']:.4g}, not the gradient norm of "
           "this loss. Return what torch.nn.utils.clip_grad_norm_ returns, computed after loss.backward().")
    first = float((params[1] - ref_params[1]).abs().max())
    if first > 1e-5 and grads[0] == 0:     # no gradient left, yet the update is wrong: zeroed before the step
        raise CheckFailure("wrong_values", f"{what}: the first update differs from the recipe's (largest weight "
                                           f"difference {first:.2g}).\nLikely mistake: {ZERO_AFTER_BACKWARD}")
    if first > 1e-5:
        raise CheckFailure("wrong_values", f"{what}: the gradients are clipped, but the first update differs from the "
                                           f"recipe's (largest weight difference {first:.2g}).\nLikely mistake: "
                                           "clipping after optimizer.step() changes nothing the step used: Clip "
                                           "BEFORE optimizer.step().")
    later = float((params[-1] - ref_params[-1]).abs().max())
    if later > 1e-4:
        raise CheckFailure("wrong_values", f"{what}: the first update is right but later ones differ (largest weight "
                                           f"difference after {STEPS} calls {later:.2g}).\nLikely mistake: no "
                                           "optimizer.zero_grad(). PyTorch adds each backward's gradients to the old "
                                           "ones: call optimizer.zero_grad() before loss.backward().")
    losses = [p["total"] for p in parts]
    expect(losses[-1] < losses[0], "wrong_values",
           f"{what}: the loss on one fixed batch did not go down over {STEPS} steps ({losses[0]:.4g} -> "
           f"{losses[-1]:.4g}).")
    return (f"(Here: loss {losses[0]:.3f} -> {losses[-1]:.3f} over {STEPS} steps on one batch, gradient norm "
            f"{ref_norm0:.2f} clipped to {STEP_CLIP}.)")


# ---------------------------------------------------------------- task 1
def _groups_by_param(groups, model, what: str) -> dict[str, tuple[float, float]]:
    """{parameter name: (lr, weight_decay)} from the learner's groups, checking each is a valid AdamW group."""
    expect_type(groups, list, what, "Return a list of dicts, one per group: [{'params': [...], 'lr': ..., "
                                    "'weight_decay': ...}, ...].")
    name_of = {id(p): n for n, p in model.named_parameters()}
    seen: dict[str, tuple[float, float]] = {}
    for g_i, g in enumerate(groups):
        expect_type(g, dict, f"{what}[{g_i}]", "Each group is a dict with 'params', 'lr' and 'weight_decay'.")
        missing = [k for k in ("params", "lr", "weight_decay") if k not in g]
        expect(not missing, "wrong_type", f"{what}[{g_i}] has no {', '.join(map(repr, missing))}; each group needs "
                                          "'params', 'lr' and 'weight_decay'.")
        for p in list(g["params"]):
            name = name_of.get(id(p))
            expect(name is not None, "wrong_values",
                   f"{what}[{g_i}] holds a tensor that is not a parameter of the model.")
            expect(name not in seen, "wrong_values",
                   f"{what}: parameter {name!r} is in two groups; AdamW needs each parameter in exactly one.")
            seen[name] = (float(g["lr"]), float(g["weight_decay"]))
    missing = [n for n in name_of.values() if n not in seen]
    if missing:
        dims = {n: p.dim() for n, p in model.named_parameters()}
        why = ("\nLikely mistake: the no-decay group (biases, norms, embeddings) is left out of the list you return."
               if all(dims[n] < 2 or "embedding" in n or "query_position" in n for n in missing) else "")
        raise CheckFailure("wrong_values", f"{what}: {len(missing)} parameter(s) are in no group, e.g. {missing[0]!r} "
                                           f"- AdamW would never train them.{why}")
    return seen


@lesson.exercise(
    "parameter_groups", task=1,
    hints=[
        "Loop over model.named_parameters(). A parameter belongs to a backbone when its name starts with "
        "'camera_backbone.' or 'lidar_backbone.' (name.startswith((..., ...)) takes a tuple).",
        "Decay: p.dim() >= 2 and 'embedding' not in name and 'query_position' not in name. Biases, norm weights "
        "and the learnable embeddings get weight_decay 0.",
        "Collect the parameters in a dict keyed by (backbone, decay); each key becomes one group "
        "{'params': [...], 'lr': lr * (backbone_lr_ratio if backbone else 1), 'weight_decay': weight_decay if "
        "decay else 0.0}.",
    ],
    success="The CNN backbones now learn at 0.4x the transformer's rate (the paper's 1e-4 vs 2.5e-4), and weight "
            "decay shrinks only the weight matrices and kernels, never the biases, norms or embeddings.",
    reference=recipe.parameter_groups,
)
def _check_parameter_groups(fn):
    model = tiny_model(1)
    for lr, ratio, wd in ((1e-3, 0.4, 0.05), (2.5e-4, 0.25, 0.07)):
        what = f"parameter_groups(model, lr={lr:g}, backbone_lr_ratio={ratio}, weight_decay={wd})"
        groups = call(fn, model, lr, ratio, wd, what=what)
        got = _groups_by_param(groups, model, what)
        want = {}
        for g in recipe.parameter_groups(model, lr, ratio, wd):
            for p in g["params"]:
                want[next(n for n, q in model.named_parameters() if q is p)] = (g["lr"], g["weight_decay"])
        names = [n for n, _ in model.named_parameters()]
        backbone = {n for n in names if n.startswith(("camera_backbone.", "lidar_backbone."))}
        wrong_lr = [n for n in names if not math.isclose(got[n][0], want[n][0], rel_tol=1e-9)]
        if wrong_lr:
            bad = set(wrong_lr)
            if bad == set(names) and all(math.isclose(got[n][0], lr * (1.0 if n in backbone else ratio))
                                         for n in names):
                why = ".\nLikely mistake: the backbone and transformer rates are swapped: the backbones get " \
                      "lr * backbone_lr_ratio, the rest lr."
            elif bad == set(names):
                why = "; every learning rate is off."
            elif bad == backbone and all(math.isclose(got[n][0], lr / ratio) for n in bad):
                why = ".\nLikely mistake: the backbones' rate is lr / backbone_lr_ratio; the ratio multiplies " \
                      "(lr * 0.4: the backbones learn slower)."
            elif bad == backbone:
                why = ".\nLikely mistake: the backbones (names starting 'camera_backbone.' or 'lidar_backbone.') " \
                      "keep the transformer's rate; they should get lr * backbone_lr_ratio."
            elif bad <= backbone:
                which = sorted({n.split(".")[0] for n in bad})
                why = f".\nLikely mistake: one backbone forgotten - the parameters of {', '.join(which)} are " \
                      f"backbone parameters too: lr * backbone_lr_ratio."
            else:
                why = "; only the backbones' parameters get lr * backbone_lr_ratio, the rest gets lr."
            raise CheckFailure("wrong_values",
                               f"{what}: {len(bad)} of {len(names)} parameters have the wrong learning rate, "
                               f"e.g. {wrong_lr[0]!r} ({got[wrong_lr[0]][0]:g}){why}")
        wrong_wd = [n for n in names if not math.isclose(got[n][1], want[n][1], rel_tol=1e-9, abs_tol=1e-12)]
        if wrong_wd:
            shape = {n: p.dim() for n, p in model.named_parameters()}
            extra = [n for n in wrong_wd if got[n][1] > 0]            # decayed, but should not be
            if all(math.isclose(got[n][1], wd) for n in names):
                why = ".\nLikely mistake: every parameter is decayed; weight decay must skip biases, norm " \
                      "parameters and embeddings (1-D tensors, embeddings)."
            elif all(got[n][1] == 0 for n in names):
                why = ".\nLikely mistake: nothing is decayed; the weight matrices and kernels (p.dim() >= 2) " \
                      "should be decayed with weight_decay."
            elif len(extra) == len(wrong_wd) and all("embedding" in n or "query_position" in n for n in extra):
                why = ".\nLikely mistake: the learnable embeddings and query positions are decayed; they are not, " \
                      "even when they are 2-D."
            elif len(extra) == len(wrong_wd) and any(shape[n] < 2 and not n.endswith("bias") for n in extra):
                why = ".\nLikely mistake: the norm layers' weights are decayed (a rule on 'bias' in the name?); " \
                      "they are 1-D, and the test is p.dim() >= 2 and not an embedding."
            else:
                why = "; decay exactly the parameters with p.dim() >= 2 that are not embeddings or query positions."
            raise CheckFailure("wrong_values", f"{what}: {len(wrong_wd)} parameters have the wrong weight decay, e.g. "
                                               f"{wrong_wd[0]!r} ({got[wrong_wd[0]][1]:g}){why}")
        try:
            torch.optim.AdamW(groups)
        except Exception as err:  # noqa: BLE001 - report what AdamW says
            raise CheckFailure("wrong_values", f"torch.optim.AdamW(your groups) raised {type(err).__name__}: {err}")
