"""Lesson 04's checks (interfuser_lite.checks.lesson04) are tested like code.

Each test below feeds a check one mistake a learner is likely to make and asserts the outcome and
the "Likely mistake: ..." line that names it (the table of docs/CHECKS.md lists them). CASES holds
the references and the wrong answers that need no diagnosis, {module: {exercise: (reference,
[(wrong answer, outcome, phrase)])}}; the generic tests of tests/test_checks.py run them (the
reference passes, the stub is "not attempted").
"""
from __future__ import annotations

import math

import pytest
import torch
from check_diagnosis import assert_diagnosed

from interfuser_lite.checks import lesson04

torch.set_num_threads(1)
check = lesson04.check


# ---------------------------------------------------------------- wrong answers a learner may write
def _attention_reference(q, k, v, mask=None):
    scores = q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])
    if mask is not None:
        scores = scores.masked_fill(~mask, float("-inf"))
    weights = scores.softmax(dim=-1)
    return weights @ v, weights


def _attention(kind):
    def fn(q, k, v, mask=None):
        d = v.shape[-1] if kind == "scale_dv" else q.shape[-1]
        if kind == "k_untransposed":
            scores = q @ k
        elif kind == "k_T":
            scores = q @ k.T
        else:
            scores = q @ k.transpose(-2, -1)
        scores = scores if kind == "no_scale" else scores / (d if kind == "scale_d" else math.sqrt(d))
        if mask is not None and kind != "ignored":
            if kind == "inverted":
                scores = scores.masked_fill(mask, float("-inf"))
            elif kind == "fill_zero":
                scores = scores.masked_fill(~mask, 0.0)
            elif kind == "mask_transposed":
                scores = scores.masked_fill(~mask.T, float("-inf"))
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
        if kind == "all_true":
            return torch.ones(N, N, dtype=torch.bool)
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

        def heads(t):
            if kind == "split_no_transpose":
                return t.reshape(B, h, -1, D // h)
            return t.view(B, -1, h, D // h).transpose(1, 2)

        q = heads(attn.q_proj(queries))
        k, v = attn.kv_proj(context).split(D, dim=-1)
        if kind == "kv_swapped":
            k, v = v, k
        k, v = heads(k), heads(v)
        scale = math.sqrt(D) if kind == "scale_D" else math.sqrt(D // h)
        w = (q @ k.transpose(-2, -1) / scale).softmax(-1)
        out = w @ v
        if kind == "no_transpose":
            out = out.reshape(B, Q, D)
        elif kind == "view_merge":
            out = out.transpose(1, 2).view(B, Q, D)
        else:
            out = out.transpose(1, 2).reshape(B, Q, D)
        if kind != "no_out_proj":
            out = attn.out_proj(out)
        weights = w[:, 0] if kind == "head0" else (w.sum(1) if kind == "sum_heads" else w.mean(1))
        return out, weights
    return fn


def test_attention_scores_not_scaled():
    assert_diagnosed(check.attention(_attention("no_scale")), "wrong_values", "divide q k^T by sqrt(d)")


def test_attention_scaled_by_d():
    assert_diagnosed(check.attention(_attention("scale_d")), "wrong_values", "not by d")


def test_attention_scaled_by_the_width_of_v():
    assert_diagnosed(check.attention(_attention("scale_dv")), "wrong_values", "not the width of v")


def test_attention_softmax_over_queries():
    assert_diagnosed(check.attention(_attention("wrong_axis")), "wrong_values", "softmax runs over the wrong axis")


def test_attention_mask_inverted():
    assert_diagnosed(check.attention(_attention("inverted")), "wrong_values", "mask is inverted")


def test_attention_mask_ignored():
    assert_diagnosed(check.attention(_attention("ignored")), "wrong_values", "mask is ignored")


def test_attention_mask_after_softmax():
    assert_diagnosed(check.attention(_attention("after_softmax")), "wrong_values", "BEFORE the softmax")


def test_attention_masked_scores_zero_not_minus_inf():
    assert_diagnosed(check.attention(_attention("fill_zero")), "wrong_values", "set to 0, not -inf")


def test_attention_k_not_transposed():
    assert_diagnosed(check.attention(_attention("k_untransposed")), "crashed", "k.transpose(-2, -1)")


def test_attention_k_diagnosis_silent_on_a_mask_crash():
    result = check.attention(_attention("mask_transposed"))
    assert result.outcome == "crashed" and "k.transpose" not in result.message, str(result)


@pytest.mark.filterwarnings("ignore:The use of `x.T`:UserWarning")   # torch's own warning, the learner sees it too
def test_attention_k_dot_T_on_a_batch():
    assert_diagnosed(check.attention(_attention("k_T")), "crashed", "k.T reverses every axis")


def test_attention_out_and_weights_swapped():
    assert_diagnosed(check.attention(_attention("swapped_return")), "wrong_shape", "wrong order")


def test_view_mask_inverted():
    assert_diagnosed(check.view_mask(_view_mask("inverted")), "wrong_values", "mask is inverted")


def test_view_mask_diagonal_only():
    assert_diagnosed(check.view_mask(_view_mask("diagonal")), "wrong_values", "only the diagonal")


def test_view_mask_causal():
    assert_diagnosed(check.view_mask(_view_mask("causal")), "wrong_values", "causal")


def test_view_mask_blocks_one_short():
    assert_diagnosed(check.view_mask(_view_mask("off_by_one")), "wrong_values", "off by one")


def test_view_mask_all_true():
    assert_diagnosed(check.view_mask(_view_mask("all_true")), "wrong_values", "every entry is True")


def test_cross_attention_single_head():
    assert_diagnosed(check.cross_attention(_cross("one_head")), "wrong_values", "single-head")


def test_cross_attention_keys_and_values_swapped():
    assert_diagnosed(check.cross_attention(_cross("kv_swapped")), "wrong_values", "keys and values are swapped")


def test_cross_attention_scaled_by_sqrt_D():
    assert_diagnosed(check.cross_attention(_cross("scale_D")), "wrong_values", "its own width")


def test_cross_attention_heads_split_without_transpose():
    assert_diagnosed(check.cross_attention(_cross("split_no_transpose")), "wrong_values", "heads are split wrongly")


def test_cross_attention_heads_merged_without_transpose():
    assert_diagnosed(check.cross_attention(_cross("no_transpose")), "wrong_values", "heads are merged wrongly")


def test_cross_attention_view_of_transposed_heads():
    assert_diagnosed(check.cross_attention(_cross("view_merge")), "crashed", "use .reshape(B, Q, D)")


def test_cross_attention_output_projection_forgotten():
    assert_diagnosed(check.cross_attention(_cross("no_out_proj")), "wrong_values", "output projection is missing")


def test_cross_attention_weights_of_one_head():
    assert_diagnosed(check.cross_attention(_cross("head0")), "wrong_values", "those of one head")


def test_cross_attention_weights_summed_over_heads():
    assert_diagnosed(check.cross_attention(_cross("sum_heads")), "wrong_values", "summed over the heads")


def test_cross_attention_self_attention():
    assert_diagnosed(check.cross_attention(_cross("self")), "wrong_shape", "self-attention")


CASES = {
    "lesson04": {
        "attention": (_attention_reference, [
            (_attention("out_only"), "wrong_type", "return out, weights"),
        ]),
        "view_mask": (_view_mask_reference, [
            (_view_mask("float"), "wrong_dtype", "bool tensor"),
            (_view_mask("numpy"), "wrong_type", "works in torch"),
        ]),
        "cross_attention": (_cross_reference, []),
    },
}
