"""Checks for lesson 03, backbones and tokens.

References: `interfuser_lite.model.fusion.sine_position_2d` (the 2D sine position
encoding) and `InterFuserLite.tokens` in `interfuser_lite.model.interfuser` (a view's
feature map -> its tokens, and its global token).

    from interfuser_lite.checks.lesson03 import check, hint, solution
    check.sine_position_2d(sine_position_2d)
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from interfuser_lite.checks._core import Diagnosis, Lesson, call, crash_diagnoses, expect
from interfuser_lite.checks._torch import expect_tensor, seeded
from interfuser_lite.model import fusion

lesson = Lesson(3)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

ATOL = 1e-5  # float32 rounding of sines and of a few sums; a real mistake is off by > 0.01


# ---------------------------------------------------------------- task 1
def _sine_variant(h: int, w: int, d: int, kind: str) -> torch.Tensor:
    """The 2D sine encoding as a known mistake computes it (for diagnoses)."""
    n_freq = d // 4
    exponent = torch.arange(n_freq, dtype=torch.float32) / (d / 2 if kind == "exponent" else n_freq)
    freqs = fusion.SINE_TEMPERATURE ** exponent

    def axis(n: int) -> torch.Tensor:
        i = torch.arange(n, dtype=torch.float32)
        if kind == "unnormalised":
            return i
        return (i if kind == "no_half" else i + 0.5) / n * 2 * math.pi

    pr = axis(h)[:, None] * freqs if kind == "times_freq" else axis(h)[:, None] / freqs
    pc = axis(w)[:, None] * freqs if kind == "times_freq" else axis(w)[:, None] / freqs
    if kind == "cos_sin":
        enc_r, enc_c = torch.cat([pr.cos(), pr.sin()], 1), torch.cat([pc.cos(), pc.sin()], 1)
    elif kind == "interleaved":  # DETR's layout: sin f0, cos f0, sin f1, cos f1, ...
        enc_r = torch.stack([pr.sin(), pr.cos()], 2).flatten(1)
        enc_c = torch.stack([pc.sin(), pc.cos()], 2).flatten(1)
    else:
        enc_r, enc_c = torch.cat([pr.sin(), pr.cos()], 1), torch.cat([pc.sin(), pc.cos()], 1)
    rows = enc_r[:, None, :].expand(h, w, d // 2)
    cols = enc_c[None, :, :].expand(h, w, d // 2)
    enc = torch.cat([cols, rows] if kind == "cols_first" else [rows, cols], dim=2)  # (h, w, d)
    if kind == "column_major":
        return enc.transpose(0, 1).reshape(h * w, d)
    return enc.reshape(h * w, d)


SINE_MISTAKES = {
    "cos_sin": "sin and cos are swapped: each half is [sin of the d/4 phases, then cos of them].",
    "interleaved": "sin and cos are interleaved (sin f0, cos f0, sin f1, ...): here each half is all d/4 sines "
                   "first, then all d/4 cosines (torch.cat, not torch.stack).",
    "cols_first": "rows and columns are swapped: the FIRST d/2 channels encode the row, the last d/2 the column.",
    "column_major": "the tokens are in column-major order: token index = row * w + col (row-major, like "
                    "`flatten`), so all the cells of row 0 come first.",
    "unnormalised": "the positions are not normalised: use (i + 0.5) / n * 2 pi, so that a 4x4 and a 7x7 grid "
                    "span the same phase range.",
    "no_half": "the positions should be cell centres: (i + 0.5) / n * 2 pi, not i / n * 2 pi.",
    "times_freq": "divide the phase by the frequency term, pos / T^(k / (d/4)), do not multiply: channel k = 0 "
                  "has wavelength 2 pi (one period over the grid), later channels ever longer ones.",
    "exponent": "the frequency exponent: k runs over the d/4 frequencies of one axis, so the term is "
                "T^(k / (d/4)), not T^(k / (d/2)).",
}


@lesson.exercise(
    "sine_position_2d", task=1,
    hints=[
        "Work one axis at a time. For the rows: pos = (arange(h) + 0.5) / h * 2 pi, shape (h,); the d/4 "
        "frequency terms are T ** (arange(d/4) / (d/4)) with T = 10000; phase = pos[:, None] / terms, (h, d/4).",
        "The row encoding is torch.cat([phase.sin(), phase.cos()], dim=1), (h, d/2); the same for the columns "
        "with w, (w, d/2).",
        "Broadcast both to (h, w, d/2) (enc_r[:, None, :].expand(h, w, d // 2) and enc_c[None, :, :]...), "
        "concatenate rows first on the last axis, then reshape(h * w, d): row-major, index = row * w + col.",
    ],
    success="Every token now carries where it sits on its grid - the same relative place on a 4x4 side grid and "
            "on the 7x7 front grid gets the same phases, and dot products between codes fall off with distance - "
            "because the transformer itself knows nothing of order.",
    reference=fusion.sine_position_2d,
)
def _check_sine(fn):
    for h, w, d in ((3, 5, 16), (7, 7, 96), (4, 4, 96), (20, 20, 32)):  # non-square first: tells rows from columns
        what = f"sine_position_2d({h}, {w}, {d})"
        got = call(fn, h, w, d, what=what)
        diagnoses = [Diagnosis(msg, variant=_sine_variant(h, w, d, kind)) for kind, msg in SINE_MISTAKES.items()]
        diagnoses.append(Diagnosis("a 2D encoding of an h x w grid has one row per cell: shape (h * w, d).",
                                   predicate=lambda g, h=h, w=w: g.ndim == 3 or g.shape[0] != h * w))
        expect_tensor(got, fusion.sine_position_2d(h, w, d), what, atol=ATOL, axes=("token", "channel"),
                      diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
def feature_tokens_reference(feature_map: torch.Tensor, proj: nn.Module, position: torch.Tensor,
                             sensor: torch.Tensor) -> torch.Tensor:
    """(B, C, h, w) -> (B, h*w, D): 1x1 projection, row-major flatten, + position + sensor embedding.

    This is `InterFuserLite.tokens` for the cells of one view (interfuser_lite/model/interfuser.py).
    """
    t = proj(feature_map).flatten(2).transpose(1, 2)  # (B, h*w, D)
    return t + position + sensor


def _tokens_case(seed: int, B: int, C: int, h: int, w: int, D: int):
    with seeded(seed):
        fmap = torch.randn(B, C, h, w).relu()  # a ReLU feature map, as the backbone outputs
        proj = nn.Conv2d(C, D, 1)
        position = fusion.sine_position_2d(h, w, D)
        sensor = 0.5 * torch.randn(D)
    return fmap, proj, position, sensor


@lesson.exercise(
    "feature_tokens", task=2,
    hints=[
        "proj is the 1x1 convolution: proj(feature_map) is (B, D, h, w). flatten(2) joins the two grid axes "
        "row-major: (B, D, h*w).",
        "Tokens are rows of a (B, N, D) sequence: swap the last two axes with .transpose(1, 2) (not .view or "
        ".reshape, which would cut the channels of different cells into one token).",
        "Then add position (h*w, D) and sensor (D,): broadcasting adds them to every batch element and "
        "(for sensor) every token.",
    ],
    success="A view is now a set of D-wide tokens, each knowing where it is (position) and which sensor saw it "
            "(sensor embedding) - so the transformer can mix all five views in one sequence and still tell "
            "them apart (paper eq. 1: v = z + s + e).",
)
def _check_tokens(fn):
    with torch.no_grad():
        for seed, (B, C, h, w, D) in enumerate(((2, 12, 3, 5, 8), (1, 96, 7, 7, 96), (3, 24, 4, 4, 16))):
            fmap, proj, position, sensor = _tokens_case(seed, B, C, h, w, D)
            what = f"feature_tokens(feature map {tuple(fmap.shape)}, proj to D={D}, position, sensor)"
            with crash_diagnoses((r"must match the size of tensor b",
                                  "the tokens must be (B, h*w, D) when position (h*w, D) is added: apply proj, "
                                  "then flatten(2).transpose(1, 2), then add position and sensor.")):
                got = call(fn, fmap.clone(), proj, position.clone(), sensor.clone(), what=what)
            z = proj(fmap)  # (B, D, h, w)
            diagnoses = [
                Diagnosis("flatten(1) merged the channels into the cells too: flatten(2) joins only the grid "
                          "axes (h, w), keeping (B, D, h*w).", predicate=lambda g: g.ndim == 2),
                Diagnosis("the tokens are the columns, not the rows: after flatten(2) the tensor is (B, D, h*w); "
                          "transpose(1, 2) makes it (B, h*w, D).",
                          predicate=lambda g, s=(B, D, h * w): tuple(g.shape) == s and s != (B, h * w, D)),
                Diagnosis("you skipped the 1x1 projection: the backbone has C channels, the transformer wants "
                          "D: apply proj to the feature map first.",
                          predicate=lambda g, s=(B, h * w, C): tuple(g.shape) == s and C != D),
                Diagnosis("the channels are scrambled: .view/.reshape(B, h*w, D) of a (B, D, h, w) tensor cuts "
                          "across channels; use flatten(2).transpose(1, 2).",
                          variant=z.reshape(B, h * w, D) + position + sensor),
                Diagnosis("the cells are in column-major order: flatten the (h, w) grid row by row "
                          "(index = row * w + col), which is what flatten(2) does on (B, D, h, w).",
                          variant=z.transpose(2, 3).flatten(2).transpose(1, 2) + position + sensor),
                Diagnosis("the position encoding is missing: add position (h*w, D) to the tokens.",
                          variant=z.flatten(2).transpose(1, 2) + sensor),
                Diagnosis("the sensor embedding is missing: add sensor (D,) to every token.",
                          variant=z.flatten(2).transpose(1, 2) + position),
            ]
            expect_tensor(got, feature_tokens_reference(fmap, proj, position, sensor), what, atol=ATOL,
                          axes=("batch", "token", "channel"), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 3
def add_global_token_reference(cells: torch.Tensor) -> torch.Tensor:
    """(B, h*w, D) -> (B, h*w + 1, D): the cells, then their mean (the view's global token).

    The order of `InterFuserLite.tokens`: each view's cells, then its global token.
    """
    return torch.cat([cells, cells.mean(dim=1, keepdim=True)], dim=1)


@lesson.exercise(
    "add_global_token", task=3,
    hints=[
        "The global token is the mean over the view's cells: cells.mean(dim=1, keepdim=True) is (B, 1, D).",
        "Append it AFTER the cells: torch.cat([cells, global_token], dim=1) is (B, h*w + 1, D).",
    ],
    success="Each view now also has one summary token - a cheap, whole-view context (is there a red light "
            "somewhere in this camera?) that any query can read in one look.",
)
def _check_global(fn):
    for seed, (B, n, D) in enumerate(((2, 49, 16), (1, 16, 96), (3, 6, 8))):
        with seeded(10 + seed):
            cells = torch.randn(B, n, D) + torch.linspace(-1, 1, n)[None, :, None]  # cells differ on average
        what = f"add_global_token(cells of shape {tuple(cells.shape)})"
        with crash_diagnoses(
                (r"Tensors must have same number of dimensions",
                 "cells.mean(dim=1) drops the token axis: keepdim=True keeps it, (B, 1, D), so that torch.cat "
                 "can append it to the cells."),
                (r"Sizes of tensors must match except in dimension [02]",
                 "concatenate along the token axis: torch.cat([cells, global_token], dim=1).")):
            got = call(fn, cells.clone(), what=what)
        diagnoses = [
            Diagnosis("the global token goes AFTER the view's cells (the model's token order: cells, then global).",
                      variant=torch.cat([cells.mean(1, keepdim=True), cells], 1)),
            Diagnosis("sum instead of mean: divide by the number of cells (the mean keeps the token on the scale "
                      "of the others whatever the grid size).",
                      variant=torch.cat([cells, cells.sum(1, keepdim=True)], 1)),
            Diagnosis("that is max-pooling: the global token is the MEAN of the cells (as the reference does).",
                      variant=torch.cat([cells, cells.amax(1, keepdim=True)], 1)),
            Diagnosis("the mean is over the wrong axis: average over the cells (dim 1), separately for each "
                      "sample of the batch.",
                      variant=torch.cat([cells, cells.mean((0, 1), keepdim=True).expand(B, 1, D)], 1)),
            Diagnosis("append exactly ONE token per view: the result is (B, h*w + 1, D).",
                      predicate=lambda g, s=(B, n + 1, D): g.ndim == 3 and tuple(g.shape) != s),
        ]
        expect_tensor(got, add_global_token_reference(cells), what, atol=ATOL, axes=("batch", "token", "channel"),
                      diagnoses=diagnoses)
    # Invariant: the global token does not depend on the order of the cells.
    perm = torch.randperm(6, generator=torch.Generator().manual_seed(3))
    cells = torch.randn(2, 6, 8, generator=torch.Generator().manual_seed(4))
    a, b = call(fn, cells.clone(), what="add_global_token(cells)"), call(fn, cells[:, perm].clone(),
                                                                          what="add_global_token(shuffled cells)")
    expect(torch.allclose(a[:, -1], b[:, -1], atol=ATOL), "wrong_values",
           "the global token changed when the cells were shuffled: it should be a mean over the cells.")
