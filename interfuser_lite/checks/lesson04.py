"""Checks for lesson 04, the fusion transformer.

References: `interfuser_lite.model.fusion.Attention` (scaled dot-product attention,
multi-head, its readable path with the weights) and `InterFuserLite`'s encoder mask for
the paper's "No attn btw views" ablation of Table 3 (`interfuser_lite/model/interfuser.py`).

    from interfuser_lite.checks.lesson04 import check, hint, solution
    check.attention(attention)
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from interfuser_lite.checks._core import CheckFailure, Diagnosis, Lesson, call, crash_diagnoses, expect
from interfuser_lite.checks._torch import expect_pair, expect_tensor, seeded
from interfuser_lite.model import fusion

lesson = Lesson(4)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

ATOL = 1e-5           # float32 rounding of a softmax and a few matrix products
ROW_SUM_ATOL = 1e-4   # rows of attention weights sum to one
LITE_VIEW_TOKENS = (50, 17, 17, 17, 50)  # lite: front 7x7 + 1, left/right/focus 4x4 + 1, LiDAR 7x7 + 1


# ---------------------------------------------------------------- task 1
def attention_reference(q, k, v, mask=None):
    """softmax(q k^T / sqrt(d)) v. q: (..., Q, d), k: (..., N, d), v: (..., N, dv); mask (Q, N) bool,
    True = may attend. Returns out (..., Q, dv) and weights (..., Q, N).

    The output is what `fusion.Attention` computes with the fused kernel
    (F.scaled_dot_product_attention), the weights what its readable path computes.
    """
    att = q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])
    if mask is not None:
        att = att.masked_fill(~mask, float("-inf"))
    weights = att.softmax(dim=-1)
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask), weights


def _attention_variant(q, k, v, mask, kind: str):
    d = q.shape[-1]
    scale = {"no_scale": 1.0, "scale_d": d, "scale_dv": math.sqrt(v.shape[-1])}.get(kind, math.sqrt(d))
    att = q @ k.transpose(-2, -1) / scale
    if mask is not None and kind == "inverted":
        att = att.masked_fill(mask, float("-inf"))
    elif mask is not None and kind == "fill_zero":
        att = att.masked_fill(~mask, 0.0)
    elif mask is not None and kind not in ("ignored", "after_softmax"):
        att = att.masked_fill(~mask, float("-inf"))
    weights = att.softmax(dim=-2 if kind == "wrong_axis" else -1)
    if kind == "after_softmax":
        weights = weights * mask
    return weights @ v, weights


ATTENTION_MISTAKES = {
    "no_scale": "the scores are not scaled: divide q k^T by sqrt(d) (d = the last axis of q), or the softmax "
                "saturates as d grows.",
    "scale_d": "divide the scores by sqrt(d), not by d.",
    "scale_dv": "scale by sqrt(d) with d = q.shape[-1], the width of q and k, not the width of v.",
    "wrong_axis": "the softmax runs over the wrong axis: each QUERY's weights over the keys sum to one, so "
                  "softmax(dim=-1).",
    "inverted": "the mask is inverted: True means 'may attend', so fill the scores where the mask is FALSE "
                "(masked_fill(~mask, -inf)).",
    "ignored": "the mask is ignored: fill the scores where mask is False with -inf before the softmax.",
    "after_softmax": "apply the mask BEFORE the softmax (scores -> -inf): zeroing weights afterwards leaves rows "
                     "that no longer sum to one.",
    "fill_zero": "the masked scores are set to 0, not -inf: exp(0) = 1, so the masked keys still get weight; "
                 "masked_fill(~mask, float('-inf')).",
}
MASK_MISTAKES = ("inverted", "ignored", "after_softmax", "fill_zero")  # visible only in the cases with a mask


def _attention_cases():
    """(q, k, v, mask) cases: batched, with heads, self-attention over blocks, a single key."""
    g = torch.Generator().manual_seed(0)
    cases = [(torch.randn(2, 5, 8, generator=g), torch.randn(2, 7, 8, generator=g),
              torch.randn(2, 7, 6, generator=g), None)]
    mask = torch.rand(4, 9, generator=g) > 0.4
    mask[:, 0] = True  # every query may attend to at least one key
    cases.append((2 * torch.randn(1, 3, 4, 16, generator=g), 2 * torch.randn(1, 3, 9, 16, generator=g),
                  torch.randn(1, 3, 9, 16, generator=g), mask))
    x = 3 * torch.randn(2, 10, 24, generator=g)
    view = torch.tensor([0] * 4 + [1] * 3 + [2] * 3)
    cases.append((x, x, x, view[:, None] == view[None, :]))
    return cases


@lesson.exercise(
    "attention", task=1,
    hints=[
        "scores = q @ k.transpose(-2, -1) / math.sqrt(d), with d = q.shape[-1]: (..., Q, N), one row per query.",
        "With a mask, scores = scores.masked_fill(~mask, float('-inf')) BEFORE the softmax: exp(-inf) = 0, so a "
        "masked key gets weight exactly 0 and the rest still sum to one.",
        "weights = scores.softmax(dim=-1) (over the keys); out = weights @ v; return out, weights.",
    ],
    success="This one line is all of the transformer's mixing: each query takes a weighted average of the values, "
            "weighted by how well its q matches each k - across any number of tokens from any sensor.",
    reference=attention_reference,
)
def _check_attention(fn):
    for i, (q, k, v, mask) in enumerate(_attention_cases()):
        what = f"attention(q {tuple(q.shape)}, k {tuple(k.shape)}, v {tuple(v.shape)}, " + \
               ("mask=None)" if mask is None else f"mask {tuple(mask.shape)})")
        # The product's own line (then, on Python >= 3.11, its caret line) and torch's shape error.
        with crash_diagnoses((r"(@|matmul|bmm)[^\n]*\n(?:[ \t]*[~^]+[ \t]*\n)?RuntimeError: [^\n]*"
                              r"(batch2 tensor|must match the size of tensor b|cannot be multiplied)",
                              "q @ k pairs each query with each key only once k's LAST two axes are swapped: "
                              "k.transpose(-2, -1) (k.T reverses every axis of a batched tensor).")):
            got = call(fn, q.clone(), k.clone(), v.clone(), None if mask is None else mask.clone(), what=what)
        out, weights = expect_pair(got, what)
        want_out, want_w = attention_reference(q, k, v, mask)
        variants = {kind: _attention_variant(q, k, v, mask, kind) for kind in ATTENTION_MISTAKES
                    if mask is not None or kind not in MASK_MISTAKES}
        diagnoses = [Diagnosis(ATTENTION_MISTAKES[kind], variant=w) for kind, (_, w) in variants.items()]
        diagnoses.append(Diagnosis("out and weights are in the wrong order: `return out, weights`.",
                                   predicate=lambda g, s=tuple(want_out.shape): tuple(g.shape) == s))
        expect_tensor(weights, want_w, f"the weights of {what}", atol=ATOL, diagnoses=diagnoses)
        diagnoses = [Diagnosis(ATTENTION_MISTAKES[kind], variant=o) for kind, (o, _) in variants.items()]
        expect_tensor(out, want_out, f"the output of {what}", atol=ATOL, diagnoses=diagnoses)
        expect(torch.allclose(weights.sum(-1), torch.ones(()), atol=ROW_SUM_ATOL), "wrong_values",
               "the weights of each query (each row) must sum to one.")
        if mask is not None:
            expect(bool((weights.detach()[..., ~mask] == 0).all()), "wrong_values",
                   "a masked key must get weight exactly 0 (fill its score with -inf before the softmax).")
    # Invariant: shuffling the keys (and their values) permutes the weights' columns and leaves the output alone.
    q, k, v, _ = _attention_cases()[0]
    perm = torch.randperm(k.shape[1], generator=torch.Generator().manual_seed(1))
    out1, w1 = expect_pair(call(fn, q.clone(), k.clone(), v.clone(), None, what="attention(q, k, v)"), "attention")
    out2, w2 = expect_pair(call(fn, q.clone(), k[:, perm].clone(), v[:, perm].clone(), None,
                                what="attention(q, shuffled k, shuffled v)"), "attention")
    expect(torch.allclose(out1, out2, atol=ATOL) and torch.allclose(w1[..., perm], w2, atol=ATOL), "wrong_values",
           "shuffling the keys together with their values must permute the weights' columns and leave the output "
           "unchanged: attention treats the tokens as a set (order comes only from the position encoding).")


# ---------------------------------------------------------------- task 2
def view_mask_reference(counts) -> torch.Tensor:
    """(N, N) bool, True where tokens i and j belong to the same view; counts = tokens per view, in order.

    InterFuserLite builds its `encoder_mask` this way (cfg.view_mask=True).
    """
    token_view = torch.repeat_interleave(torch.arange(len(counts)), torch.as_tensor(list(counts)))  # (N,)
    return token_view[:, None] == token_view[None, :]


def _short_blocks(counts) -> torch.Tensor:
    """The mask with each view's block one token short (an off-by-one slice)."""
    N = sum(counts)
    m = torch.zeros(N, N, dtype=torch.bool)
    start = 0
    for c in counts:
        m[start:start + c - 1, start:start + c - 1] = True
        start += c
    return m


@lesson.exercise(
    "view_mask", task=2,
    hints=[
        "Label every token with its view: for counts = [3, 2] the labels are [0, 0, 0, 1, 1] "
        "(torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))).",
        "Two tokens may attend to each other when their labels are equal: labels[:, None] == labels[None, :] "
        "is the (N, N) bool mask, one block of True per view on the diagonal.",
    ],
    success="With this mask each view is encoded on its own, as if there were five separate encoders: the "
            "paper's 'No attn btw views' row of Table 3, which loses 9% of the driving score and 15% of the "
            "infraction score: the fusion is the attention across views.",
)
def _check_view_mask(fn):
    from interfuser_lite.model.config import PRESETS
    from interfuser_lite.model.interfuser import InterFuserLite

    with seeded(0):
        model_mask = InterFuserLite(PRESETS["lite"].replace(view_mask=True)).encoder_mask  # (151, 151)
    cases = [(list(LITE_VIEW_TOKENS), model_mask), ([3, 1, 2], None), ([2, 2], None), ([5], None)]
    for counts, want in cases:
        want = view_mask_reference(counts) if want is None else want
        N = sum(counts)
        what = f"view_mask({counts})"
        got = call(fn, list(counts), what=what)
        diagnoses = [
            Diagnosis("the mask is inverted: True means 'may attend', and a token may attend to its OWN view.",
                      variant=~want),
            Diagnosis("every entry is True: that lets every token attend to every view (the full model); the "
                      "ablation keeps only the blocks where query and key share a view.",
                      variant=torch.ones(N, N, dtype=torch.bool) if len(counts) > 1 else None),
            Diagnosis("only the diagonal is True: a token may attend to every token of its view, not just itself.",
                      variant=torch.eye(N, dtype=torch.bool)),
            Diagnosis("that is a causal (lower-triangular) mask, as in GPT: here the blocks are the views, and "
                      "inside a view every token sees every other.", variant=torch.ones(N, N, dtype=torch.bool).tril()),
            Diagnosis("off by one: a view with c tokens starting at s covers the slice s:s + c (c tokens), then "
                      "the next view starts at s + c.", variant=_short_blocks(counts)),
            Diagnosis("the mask has one row and one column per token: N = sum(counts).",
                      predicate=lambda g, N=N: tuple(g.shape) != (N, N)),
        ]
        if torch.is_tensor(got) and got.dtype != torch.bool:
            raise CheckFailure("wrong_dtype", f"{what} should be a bool tensor (True = may attend), got {got.dtype}: "
                                              f"attention's masked_fill(~mask, ...) needs bools.")
        expect_tensor(got, want, what, atol=0, dtype="b", axes=("query token", "key token"), diagnoses=diagnoses)
    # Invariant: with this mask, attention puts no weight across views.
    with seeded(1):
        attn = fusion.Attention(16, 2)
        x = torch.randn(1, sum(LITE_VIEW_TOKENS), 16)
    mask = call(fn, list(LITE_VIEW_TOKENS), what=f"view_mask({list(LITE_VIEW_TOKENS)})")
    with torch.no_grad():
        weights = attn(x, mask=mask, need_weights=True)[1][0]  # (N, N)
    crossing = float(weights[~view_mask_reference(LITE_VIEW_TOKENS)].sum())
    expect(crossing == 0.0, "wrong_values", f"attention with your mask still puts weight {crossing:.3g} across views.")
    return "(Checked: attention with your mask puts weight exactly 0 on other views' tokens.)"


# ---------------------------------------------------------------- task 3
def _cross_variant(queries, memory, attn, kind: str):
    """Multi-head cross-attention as a known mistake computes it: (out, weights)."""
    B, Q, D = queries.shape
    h = 1 if kind == "one_head" else attn.n_heads

    def heads(t: torch.Tensor) -> torch.Tensor:   # (B, T, D) -> (B, h, T, D/h)
        if kind == "split_no_transpose":        # a view straight to (B, h, T, D/h) cuts across the tokens
            return t.reshape(B, h, -1, D // h)
        return t.reshape(B, -1, h, D // h).transpose(1, 2)

    q = heads(attn.q_proj(queries))
    k, v = attn.kv_proj(memory).split(D, dim=2)
    if kind == "kv_swapped":
        k, v = v, k
    k, v = heads(k), heads(v)
    scale = math.sqrt(D) if kind == "scale_D" else math.sqrt(D // h)
    w = (q @ k.transpose(-2, -1) / scale).softmax(-1)  # (B, h, Q, N)
    out = w @ v  # (B, h, Q, D/h)
    out = out.reshape(B, Q, D) if kind == "no_transpose" else out.transpose(1, 2).reshape(B, Q, D)
    out = out if kind == "no_out_proj" else attn.out_proj(out)
    weights = {"head0": w[:, 0], "sum_heads": w.sum(1)}.get(kind, w.mean(1))
    return out, weights


CROSS_MISTAKES = {
    "one_head": "that is single-head attention over all D channels: split q, k and v into n_heads heads of "
                "D // n_heads channels (view(B, -1, h, D // h).transpose(1, 2)), attend per head.",
    "split_no_transpose": "the heads are split wrongly: view(B, T, h, D // h), then transpose(1, 2); a view "
                          "straight to (B, h, T, D // h) mixes the channels of different tokens.",
    "kv_swapped": "keys and values are swapped: kv_proj(memory).split(D, dim=-1) gives (k, v) in that order.",
    "scale_D": "scale each head's scores by sqrt(D // n_heads), its own width, not by sqrt(D).",
    "no_transpose": "the heads are merged wrongly: (B, h, Q, D/h) must go back to (B, Q, h, D/h) with "
                    "transpose(1, 2) before reshape(B, Q, D), so each query's heads sit side by side.",
    "no_out_proj": "the output projection is missing: apply attn.out_proj to the merged heads.",
    "head0": "the weights are those of one head: return their mean over the heads.",
    "sum_heads": "the weights are summed over the heads: take the mean (each row must still sum to one).",
}


@lesson.exercise(
    "cross_attention", task=3,
    hints=[
        "q = attn.q_proj(queries) (B, Q, D); k, v = attn.kv_proj(memory).split(D, dim=-1), each (B, N, D). "
        "Keys and values come from the memory (the encoder's tokens), only q from the queries.",
        "Split heads: x.view(B, -1, h, D // h).transpose(1, 2) gives (B, h, tokens, D // h); then your "
        "attention(q, k, v) (or F.scaled_dot_product_attention and the softmax) works per head.",
        "Merge: out.transpose(1, 2).reshape(B, Q, D), then attn.out_proj(out); the weights are (B, h, Q, N) "
        "-> .mean(dim=1).",
    ],
    success="This is how every decoder query reads the scene: a waypoint, a density-map cell or the traffic query "
            "asks its own question (q) of all 151 fused tokens, and each head may look at different ones.",
)
def _check_cross(fn):
    for seed, (B, Q, N, D, h) in enumerate(((2, 5, 9, 16, 4), (1, 11, 151, 96, 4), (2, 3, 6, 8, 1))):
        with seeded(20 + seed):
            attn = fusion.Attention(D, h)
            queries, memory = torch.randn(B, Q, D), torch.randn(B, N, D)
        what = f"cross_attention(queries {tuple(queries.shape)}, memory {tuple(memory.shape)}, attn with {h} heads)"
        with crash_diagnoses((r"view size is not compatible with input tensor's size and stride",
                              "after transpose(1, 2) the heads are not contiguous in memory, so .view cannot "
                              "merge them: use .reshape(B, Q, D) (or .contiguous().view(B, Q, D)).")):
            got = call(fn, queries.clone(), memory.clone(), attn, what=what)
        out, weights = expect_pair(got, what)
        with torch.no_grad():
            want_out, want_w = attn(queries, context=memory, need_weights=True)
            variants = {kind: _cross_variant(queries, memory, attn, kind) for kind in CROSS_MISTAKES
                        if h > 1 or kind in ("kv_swapped", "no_out_proj")}
        diagnoses = [Diagnosis(CROSS_MISTAKES[kind], variant=w) for kind, (_, w) in variants.items()
                     if kind not in ("no_transpose", "no_out_proj")]
        diagnoses.append(Diagnosis("these look like self-attention weights: the keys come from the memory, so "
                                   "the weights are (B, Q, N) with N the number of memory tokens.",
                                   predicate=lambda g, Q=Q: g.ndim == 3 and g.shape[-1] == Q and Q != N))
        expect_tensor(weights, want_w, f"the weights of {what}", atol=ATOL, axes=("batch", "query", "token"),
                      diagnoses=diagnoses)
        diagnoses = [Diagnosis(CROSS_MISTAKES[kind], variant=o) for kind, (o, _) in variants.items()
                     if kind not in ("head0", "sum_heads")]
        expect_tensor(out, want_out, f"the output of {what}", atol=ATOL, axes=("batch", "query", "channel"),
                      diagnoses=diagnoses)
