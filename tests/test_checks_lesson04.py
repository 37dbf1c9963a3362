"""Lesson 04's checks are tested like code: each passes the reference, reports not attempted on
the stub, and fails each plausible wrong answer below with its intended outcome and message.

CASES has the layout of tests/test_checks.py's CASES: {module: {exercise: (reference, [(wrong
answer, outcome, phrase of the message)])}}.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
"""
from __future__ import annotations

import math

import torch

torch.set_num_threads(1)


# ---------------------------------------------------------------- wrong answers a learner may write
def _attention_reference(q, k, v, mask=None):
    scores = q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])
    if mask is not None:
        scores = scores.masked_fill(~mask, float("-inf"))
    weights = scores.softmax(dim=-1)
    return weights @ v, weights


def _attention(kind):
    def fn(q, k, v, mask=None):
        d = q.shape[-1]
        scores = q @ k.transpose(-2, -1)
        scores = scores if kind == "no_scale" else scores / (d if kind == "scale_d" else math.sqrt(d))
        if mask is not None and kind != "ignored":
            if kind == "inverted":
                scores = scores.masked_fill(mask, float("-inf"))
            elif kind != "after_softmax":
                scores = scores.masked_fill(~mask, float("-inf"))
        weights = scores.softmax(dim=-2 if kind == "wrong_axis" else -1)
        if kind == "after_softmax" and mask is not None:
            weights = weights * mask
        if kind == "swapped_return":
            return weights, weights @ v
        if kind == "out_only":
            return weights @ v
        return weights @ v, weights
    return fn


def _view_mask_reference(counts):
    labels = torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))
    return labels[:, None] == labels[None, :]


def _view_mask(kind):
    def fn(counts):
        N = sum(counts)
        if kind == "diagonal":
            return torch.eye(N, dtype=torch.bool)
        if kind == "causal":
            return torch.ones(N, N, dtype=torch.bool).tril()
        mask = torch.zeros(N, N, dtype=torch.bool)
        start = 0
        for c in counts:
            stop = start + c - 1 if kind == "off_by_one" else start + c
            mask[start:stop, start:stop] = True
            start += c
        if kind == "inverted":
            return ~mask
        if kind == "float":
            return mask.float()
        if kind == "numpy":
            return mask.numpy()
        return mask
    return fn


def _cross_reference(queries, memory, attn):
    return attn(queries, context=memory, need_weights=True)


def _cross(kind):
    def fn(queries, memory, attn):
        B, Q, D = queries.shape
        h = 1 if kind == "one_head" else attn.n_heads
        context = queries if kind == "self" else memory
        q = attn.q_proj(queries).view(B, -1, h, D // h).transpose(1, 2)
        k, v = attn.kv_proj(context).split(D, dim=-1)
        if kind == "kv_swapped":
            k, v = v, k
        k = k.view(B, -1, h, D // h).transpose(1, 2)
        v = v.view(B, -1, h, D // h).transpose(1, 2)
        scale = math.sqrt(D) if kind == "scale_D" else math.sqrt(D // h)
        w = (q @ k.transpose(-2, -1) / scale).softmax(-1)
        out = w @ v
        out = out.reshape(B, Q, D) if kind == "no_transpose" else out.transpose(1, 2).reshape(B, Q, D)
        if kind != "no_out_proj":
            out = attn.out_proj(out)
        weights = w[:, 0] if kind == "head0" else (w.sum(1) if kind == "sum_heads" else w.mean(1))
        return out, weights
    return fn


CASES = {
    "lesson04": {
        "attention": (_attention_reference, [
            (_attention("no_scale"), "wrong_values", "divide q k^T by sqrt(d)"),
            (_attention("scale_d"), "wrong_values", "not by d"),
            (_attention("wrong_axis"), "wrong_values", "softmax runs over the wrong axis"),
            (_attention("inverted"), "wrong_values", "mask is inverted"),
            (_attention("ignored"), "wrong_values", "mask is ignored"),
            (_attention("after_softmax"), "wrong_values", "BEFORE the softmax"),
            (_attention("swapped_return"), "wrong_shape", "wrong order"),
            (_attention("out_only"), "wrong_type", "return out, weights"),
        ]),
        "view_mask": (_view_mask_reference, [
            (_view_mask("inverted"), "wrong_values", "mask is inverted"),
            (_view_mask("diagonal"), "wrong_values", "only the diagonal"),
            (_view_mask("causal"), "wrong_values", "causal"),
            (_view_mask("off_by_one"), "wrong_values", "off by one"),
            (_view_mask("float"), "wrong_dtype", "bool tensor"),
            (_view_mask("numpy"), "wrong_type", "works in torch"),
        ]),
        "cross_attention": (_cross_reference, [
            (_cross("one_head"), "wrong_values", "single-head"),
            (_cross("kv_swapped"), "wrong_values", "keys and values are swapped"),
            (_cross("scale_D"), "wrong_values", "its own width"),
            (_cross("no_transpose"), "wrong_values", "heads are merged wrongly"),
            (_cross("no_out_proj"), "wrong_values", "output projection is missing"),
            (_cross("head0"), "wrong_values", "those of one head"),
            (_cross("sum_heads"), "wrong_values", "summed over the heads"),
            (_cross("self"), "wrong_shape", "self-attention"),
        ]),
    },
}
