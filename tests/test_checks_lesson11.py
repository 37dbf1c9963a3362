"""Lesson 11's checks (interfuser_lite.checks.lesson11): each passes the reference, reports the stub as not
attempted, and fails plausible wrong answers with its intended message. Neither needs committed results.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
"""
from __future__ import annotations

import numpy as np

from interfuser_lite import viz
from interfuser_lite.world import metrics

SCORES = ("DS", "RC", "IS")


def _table_row(results, kind="ok"):
    by_seed = {}
    for r in results:
        by_seed.setdefault(r["seed"], []).append(r)
    per_seed = {s: {k: np.mean([r[k] for r in rs]) for k in SCORES} for s, rs in by_seed.items()}
    mean = {k: float(np.mean([row[k] for row in per_seed.values()])) for k in SCORES}
    if kind == "pooled_mean":
        mean = {k: float(np.mean([r[k] for r in results])) for k in SCORES}
    if kind == "std_over_routes":
        std = {k: float(np.std([r[k] for r in results])) for k in SCORES}
    else:
        ddof = 1 if kind == "ddof1" else 0
        std = {k: float(np.std([row[k] for row in per_seed.values()], ddof=ddof)) for k in SCORES}
    return mean, std


def _tr(kind):
    return lambda results: _table_row(results, kind)


def _view_attention(attention, layout, view, queries, kind="ok"):
    lay = layout[view]
    h, w = lay["grid"]
    start = lay["start"] + (1 if kind == "shifted" else 0)
    cells = attention[queries, start:start + h * w]
    m = cells.sum(0) if kind == "sum" else cells.mean(0)
    if kind == "renormalised":
        m = m / m.sum()
    if kind == "transposed":
        return m.reshape(w, h)
    if kind == "column_major":
        return m.reshape(h, w, order="F")
    return m.reshape(h, w)


def _va(kind):
    return lambda *a: _view_attention(*a, kind=kind)


CASES = {
    "table_row": (lambda results: (metrics.aggregate(results)["mean"], metrics.aggregate(results)["std"]), [
        (_tr("std_over_routes"), "wrong_values", "std over seeds of"),
        (_tr("ddof1"), "wrong_values", "ddof=1"),
        (_tr("pooled_mean"), "wrong_values", "pools all routes"),
    ]),
    "view_attention": (viz.view_attention, [
        (_va("transposed"), "wrong_shape", "transposed"),
        (_va("column_major"), "wrong_values", "column-major"),
        (_va("sum"), "wrong_values", "summed over the queries"),
        (_va("renormalised"), "wrong_values", "renormalised"),
        (_va("shifted"), "wrong_values", "shifted by one token"),
    ]),
}
