"""Lesson 11's checks (interfuser_lite.checks.lesson11): each passes the reference, reports the stub as not
attempted, and fails plausible wrong answers with its intended message. Neither needs committed results.

The generic tests that run CASES are in tests/test_checks.py (they cover every lesson's CASES).
Below them, one test per diagnosed mistake (the rows of docs/CHECKS.md): it feeds the check that
wrong answer and asserts the outcome and the mistake its "Likely mistake" line names.
"""
from __future__ import annotations

import numpy as np
from check_diagnosis import assert_diagnosed as _likely  # the shared diagnosis assertion

from interfuser_lite import viz
from interfuser_lite.checks import lesson11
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
    if kind == "ds_product":
        mean["DS"] = mean["RC"] * mean["IS"]
    if kind == "by_position":   # the first len / n results taken as seed 1, and so on
        n = len(by_seed)
        runs = [results[i * len(results) // n:(i + 1) * len(results) // n] for i in range(n)]
        per_seed = {i: {k: np.mean([r[k] for r in rs]) for k in SCORES} for i, rs in enumerate(runs)}
        mean = {k: float(np.mean([row[k] for row in per_seed.values()])) for k in SCORES}
    if kind == "std_over_routes":
        std = {k: float(np.std([r[k] for r in results])) for k in SCORES}
    elif kind == "variance":
        std = {k: float(np.var([row[k] for row in per_seed.values()])) for k in SCORES}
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
    cells = attention[:, start:start + h * w] if kind == "all_queries" else attention[queries, start:start + h * w]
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


# ---------------------------------------------------------------- table_row: each diagnosed mistake
def test_table_row_std_over_routes():
    _likely(lesson11.check.table_row(_tr("std_over_routes")), "wrong_values", "std over seeds of")


def test_table_row_sample_std():
    _likely(lesson11.check.table_row(_tr("ddof1")), "wrong_values", "ddof=1")


def test_table_row_pooled_mean():
    _likely(lesson11.check.table_row(_tr("pooled_mean")), "wrong_values", "pools all routes")


def test_table_row_ds_product_of_means():
    _likely(lesson11.check.table_row(_tr("ds_product")), "wrong_values", "mean RC x mean IS")


def test_table_row_variance():
    _likely(lesson11.check.table_row(_tr("variance")), "wrong_values", "the variance")


def test_table_row_seeds_by_position():
    _likely(lesson11.check.table_row(_tr("by_position")), "wrong_values", "group them by r['seed']")


# ---------------------------------------------------------------- view_attention: each diagnosed mistake
def test_view_attention_transposed():
    _likely(lesson11.check.view_attention(_va("transposed")), "wrong_shape", "transposed")


def test_view_attention_column_major():
    _likely(lesson11.check.view_attention(_va("column_major")), "wrong_values", "column-major")


def test_view_attention_summed_over_queries():
    _likely(lesson11.check.view_attention(_va("sum")), "wrong_values", "summed over the queries")


def test_view_attention_every_query():
    _likely(lesson11.check.view_attention(_va("all_queries")), "wrong_values", "average over every query")


def test_view_attention_renormalised():
    _likely(lesson11.check.view_attention(_va("renormalised")), "wrong_values", "renormalised")


def test_view_attention_shifted_by_one_token():
    _likely(lesson11.check.view_attention(_va("shifted")), "wrong_values", "shifted by one token")
