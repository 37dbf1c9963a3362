"""Lesson 03's checks are tested like code: each passes the reference, reports not attempted on
the stub, and fails each plausible wrong answer below with its intended outcome and message.

CASES has the layout of tests/test_checks.py's CASES: {module: {exercise: (reference, [(wrong
answer, outcome, phrase of the message)])}}.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
"""
from __future__ import annotations

import math

import torch

from interfuser_lite.model import fusion

torch.set_num_threads(1)


# ---------------------------------------------------------------- wrong answers a learner may write
def _sine(kind):
    def fn(h, w, d):
        n = d // 4
        freqs = 10000.0 ** (torch.arange(n, dtype=torch.float32) / n)

        def phase(m):
            i = torch.arange(m, dtype=torch.float32)
            pos = i if kind == "unnormalised" else (i + 0.5) / m * 2 * math.pi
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
        if kind == "no_transpose":
            return z.flatten(2) + sensor[:, None]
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
        raise AssertionError(kind)
    return fn


def _feature_tokens_reference(feature_map, proj, position, sensor):
    return proj(feature_map).flatten(2).transpose(1, 2) + position + sensor


def _add_global_reference(cells):
    return torch.cat([cells, cells.mean(dim=1, keepdim=True)], dim=1)


CASES = {
    "lesson03": {
        "sine_position_2d": (fusion.sine_position_2d, [
            (_sine("cos_sin"), "wrong_values", "sin and cos are swapped"),
            (_sine("interleaved"), "wrong_values", "interleaved"),
            (_sine("cols_first"), "wrong_values", "rows and columns are swapped"),
            (_sine("column_major"), "wrong_values", "column-major"),
            (_sine("unnormalised"), "wrong_values", "not normalised"),
            (_sine("times_freq"), "wrong_values", "do not multiply"),
            (_sine("grid"), "wrong_shape", "one row per cell"),
            (_sine("numpy"), "wrong_type", "works in torch"),
        ]),
        "feature_tokens": (_feature_tokens_reference, [
            (_tokens("no_transpose"), "wrong_shape", "transpose(1, 2)"),
            (_tokens("no_proj"), "wrong_shape", "skipped the 1x1 projection"),
            (_tokens("reshape"), "wrong_values", "channels are scrambled"),
            (_tokens("column_major"), "wrong_values", "column-major"),
            (_tokens("no_position"), "wrong_values", "position encoding is missing"),
            (_tokens("no_sensor"), "wrong_values", "sensor embedding is missing"),
        ]),
        "add_global_token": (_add_global_reference, [
            (_global("first"), "wrong_values", "AFTER the view's cells"),
            (_global("sum"), "wrong_values", "sum instead of mean"),
            (_global("max"), "wrong_values", "max-pooling"),
            (_global("batch_mean"), "wrong_values", "wrong axis"),
            (_global("only_global"), "wrong_shape", "exactly ONE token"),
            (_global("first_cell"), "wrong_values", "off by more than"),
        ]),
    },
}
