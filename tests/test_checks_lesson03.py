"""Lesson 03's checks (interfuser_lite.checks.lesson03) are tested like code.

Each test below feeds a check one mistake a learner is likely to make and asserts the outcome and
the "Likely mistake: ..." line that names it (the table of docs/CHECKS.md lists them). CASES holds
the references and the wrong answers that need no diagnosis, {module: {exercise: (reference,
[(wrong answer, outcome, phrase)])}}; the generic tests of tests/test_checks.py run them (the
reference passes, the stub is "not attempted").
"""
from __future__ import annotations

import math

import torch
from check_diagnosis import assert_diagnosed

from interfuser_lite.checks import lesson03
from interfuser_lite.model import fusion

torch.set_num_threads(1)
check = lesson03.check


# ---------------------------------------------------------------- wrong answers a learner may write
def _sine(kind):
    def fn(h, w, d):
        n = d // 4
        freqs = 10000.0 ** (torch.arange(n, dtype=torch.float32) / (d / 2 if kind == "exponent" else n))

        def phase(m):
            i = torch.arange(m, dtype=torch.float32)
            pos = {"unnormalised": i, "no_half": i / m * 2 * math.pi}.get(kind, (i + 0.5) / m * 2 * math.pi)
            return pos[:, None] * freqs if kind == "times_freq" else pos[:, None] / freqs

        pr, pc = phase(h), phase(w)
        if kind == "cos_sin":
            er, ec = torch.cat([pr.cos(), pr.sin()], 1), torch.cat([pc.cos(), pc.sin()], 1)
        elif kind == "interleaved":
            er, ec = torch.stack([pr.sin(), pr.cos()], 2).flatten(1), torch.stack([pc.sin(), pc.cos()], 2).flatten(1)
        else:
            er, ec = torch.cat([pr.sin(), pr.cos()], 1), torch.cat([pc.sin(), pc.cos()], 1)
        out = torch.zeros(h, w, d)
        for r in range(h):           # a loop, as a learner may write it
            for c in range(w):
                out[r, c] = torch.cat([ec[c], er[r]]) if kind == "cols_first" else torch.cat([er[r], ec[c]])
        if kind == "column_major":
            return out.transpose(0, 1).reshape(h * w, d)
        if kind == "grid":
            return out
        if kind == "numpy":
            return out.reshape(h * w, d).numpy()
        return out.reshape(h * w, d)
    return fn


def _tokens(kind):
    def fn(feature_map, proj, position, sensor):
        B, _, h, w = feature_map.shape
        if kind == "no_proj":
            return feature_map.flatten(2).transpose(1, 2)  # and so nothing else fits either
        z = proj(feature_map)
        D = z.shape[1]
        if kind == "no_transpose":       # position (h*w, D) does not broadcast onto (B, D, h*w)
            return z.flatten(2) + position + sensor
        if kind == "position_transposed":  # ... so the learner turned position and sensor instead
            return z.flatten(2) + position.T + sensor[:, None]
        if kind == "flatten1":
            return z.flatten(1)
        if kind == "reshape":
            return z.reshape(B, h * w, D) + position + sensor
        if kind == "column_major":
            return z.permute(0, 3, 2, 1).reshape(B, h * w, D) + position + sensor
        t = z.flatten(2).transpose(1, 2)
        if kind == "no_position":
            return t + sensor
        if kind == "no_sensor":
            return t + position
        raise AssertionError(kind)
    return fn


def _global(kind):
    def fn(cells):
        if kind == "first":
            return torch.cat([cells.mean(1, keepdim=True), cells], 1)
        if kind == "sum":
            return torch.cat([cells, cells.sum(1, keepdim=True)], 1)
        if kind == "max":
            return torch.cat([cells, cells.max(1, keepdim=True).values], 1)
        if kind == "batch_mean":
            return torch.cat([cells, cells.mean((0, 1), keepdim=True).expand(cells.shape[0], 1, -1)], 1)
        if kind == "only_global":
            return cells.mean(1, keepdim=True)
        if kind == "first_cell":
            return torch.cat([cells, cells[:, :1]], 1)
        if kind == "no_keepdim":
            return torch.cat([cells, cells.mean(1)], 1)
        if kind == "cat_dim0":
            return torch.cat([cells, cells.mean(1, keepdim=True)], 0)
        raise AssertionError(kind)
    return fn


def _feature_tokens_reference(feature_map, proj, position, sensor):
    return proj(feature_map).flatten(2).transpose(1, 2) + position + sensor


def _add_global_reference(cells):
    return torch.cat([cells, cells.mean(dim=1, keepdim=True)], dim=1)


# ---------------------------------------------------------------- task 1: sine_position_2d
def test_sine_position_2d_cos_before_sin():
    assert_diagnosed(check.sine_position_2d(_sine("cos_sin")), "wrong_values", "sin and cos are swapped")


def test_sine_position_2d_sin_cos_interleaved():
    assert_diagnosed(check.sine_position_2d(_sine("interleaved")), "wrong_values", "interleaved")


def test_sine_position_2d_columns_first():
    assert_diagnosed(check.sine_position_2d(_sine("cols_first")), "wrong_values", "rows and columns are swapped")


def test_sine_position_2d_column_major_tokens():
    assert_diagnosed(check.sine_position_2d(_sine("column_major")), "wrong_values", "column-major")


def test_sine_position_2d_positions_not_normalised():
    assert_diagnosed(check.sine_position_2d(_sine("unnormalised")), "wrong_values", "not normalised")


def test_sine_position_2d_cell_edges_not_centres():
    assert_diagnosed(check.sine_position_2d(_sine("no_half")), "wrong_values", "cell centres")


def test_sine_position_2d_multiplied_by_the_frequency_term():
    assert_diagnosed(check.sine_position_2d(_sine("times_freq")), "wrong_values", "do not multiply")


def test_sine_position_2d_exponent_over_d_half():
    assert_diagnosed(check.sine_position_2d(_sine("exponent")), "wrong_values", "frequency exponent")


def test_sine_position_2d_grid_not_flattened():
    assert_diagnosed(check.sine_position_2d(_sine("grid")), "wrong_shape", "one row per cell")


# ---------------------------------------------------------------- task 2: feature_tokens
def test_feature_tokens_not_transposed_breaks_the_position_sum():
    assert_diagnosed(check.feature_tokens(_tokens("no_transpose")), "crashed", "flatten(2).transpose(1, 2)")


def test_feature_tokens_channels_as_tokens():
    assert_diagnosed(check.feature_tokens(_tokens("position_transposed")), "wrong_shape",
                     "tokens are the columns, not the rows")


def test_feature_tokens_projection_skipped():
    assert_diagnosed(check.feature_tokens(_tokens("no_proj")), "wrong_shape", "skipped the 1x1 projection")


def test_feature_tokens_flatten_from_axis_1():
    assert_diagnosed(check.feature_tokens(_tokens("flatten1")), "wrong_shape", "flatten(1) merged the channels")


def test_feature_tokens_reshape_scrambles_channels():
    assert_diagnosed(check.feature_tokens(_tokens("reshape")), "wrong_values", "channels are scrambled")


def test_feature_tokens_column_major_cells():
    assert_diagnosed(check.feature_tokens(_tokens("column_major")), "wrong_values", "column-major")


def test_feature_tokens_position_forgotten():
    assert_diagnosed(check.feature_tokens(_tokens("no_position")), "wrong_values", "position encoding is missing")


def test_feature_tokens_sensor_embedding_forgotten():
    assert_diagnosed(check.feature_tokens(_tokens("no_sensor")), "wrong_values", "sensor embedding is missing")


# ---------------------------------------------------------------- task 3: add_global_token
def test_add_global_token_put_first():
    assert_diagnosed(check.add_global_token(_global("first")), "wrong_values", "AFTER the view's cells")


def test_add_global_token_sum_not_mean():
    assert_diagnosed(check.add_global_token(_global("sum")), "wrong_values", "sum instead of mean")


def test_add_global_token_max_pooled():
    assert_diagnosed(check.add_global_token(_global("max")), "wrong_values", "max-pooling")


def test_add_global_token_mean_over_the_batch_too():
    assert_diagnosed(check.add_global_token(_global("batch_mean")), "wrong_values", "wrong axis")


def test_add_global_token_only_the_global_token():
    assert_diagnosed(check.add_global_token(_global("only_global")), "wrong_shape", "exactly ONE token")


def test_add_global_token_keepdim_forgotten():
    assert_diagnosed(check.add_global_token(_global("no_keepdim")), "crashed", "keepdim=True")


def test_add_global_token_concatenated_on_the_batch_axis():
    assert_diagnosed(check.add_global_token(_global("cat_dim0")), "crashed", "along the token axis")


CASES = {
    "lesson03": {
        "sine_position_2d": (fusion.sine_position_2d, [
            (_sine("numpy"), "wrong_type", "works in torch"),
        ]),
        "feature_tokens": (_feature_tokens_reference, []),
        "add_global_token": (_add_global_reference, [
            (_global("first_cell"), "wrong_values", "off by more than"),   # a copied cell: located, nothing to name
        ]),
    },
}
