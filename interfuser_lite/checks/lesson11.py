"""Checks for lesson 11, ablations and interpretability (reference: `interfuser_lite.world.metrics.aggregate`,
`interfuser_lite.viz.view_attention`).

    from interfuser_lite.checks.lesson11 import check, hint, solution
    check.table_row(table_row)
"""
from __future__ import annotations

import numpy as np

from interfuser_lite import viz
from interfuser_lite.checks._core import CheckFailure, Diagnosis, Lesson, call, expect, expect_array, expect_type
from interfuser_lite.world import metrics

lesson = Lesson(11)
check, hint, solution = lesson.check, lesson.hint, lesson.solution

SCORES = ("DS", "RC", "IS")


# ---------------------------------------------------------------- task 1
def _results(seed: int, seeds: tuple[int, ...], routes: int, drop_last: bool = False) -> list[dict]:
    """Per-route results of several seeds, interleaved (route-major, as a parallel run may write them)."""
    rng = np.random.default_rng(seed)
    out = []
    for r in range(routes):
        for s in seeds:
            if drop_last and s == seeds[-1] and r == routes - 1:
                continue                      # one route of the last seed is missing (a crashed run)
            rc = 100.0 if rng.random() < 0.6 else float(rng.uniform(20.0, 100.0))
            is_ = float(rng.choice([1.0, 0.6, 0.5, 0.36, 0.7, 0.42]))
            out.append({"route": f"short-{r:02d}", "seed": int(s), "RC": rc, "IS": is_, "DS": rc * is_,
                        "completed_m": rc / 100 * 400.0, "events": []})
    return out


def _row(results: list[dict], kind: str = "ok") -> np.ndarray:
    """[mean DS, RC, IS, std DS, RC, IS] as the reference or a known mistake computes them."""
    agg = metrics.aggregate(results)
    mean = [agg["mean"][k] for k in SCORES]
    std = [agg["std"][k] for k in SCORES]
    per_seed = agg["per_seed"]
    if kind == "std_over_routes":
        std = [float(np.std([r[k] for r in results])) for k in SCORES]
    elif kind == "ddof1":
        std = [float(np.std([row[k] for row in per_seed.values()], ddof=1)) for k in SCORES]
    elif kind == "pooled_mean":
        mean = [float(np.mean([r[k] for r in results])) for k in SCORES]
    elif kind == "ds_product":
        mean[0] = mean[1] * mean[2]
    elif kind == "variance":
        std = [s * s for s in std]
    elif kind == "by_position":      # consecutive chunks of len / n_seeds results taken as the seeds
        chunks = np.array_split(np.arange(len(results)), len(per_seed))
        runs = [[float(np.mean([results[i][k] for i in c])) for k in SCORES] for c in chunks]
        mean, std = list(np.mean(runs, axis=0)), list(np.std(runs, axis=0))
    return np.array(mean + std)


@lesson.exercise(
    "table_row", task=1,
    hints=[
        "Group the results by r['seed'] first (they are not sorted). For each seed, the mean over its routes of "
        "DS, RC and IS - that is one run of the benchmark.",
        "Then over the seeds: np.mean and np.std of the per-seed means (np.std's default, ddof=0, as the "
        "library's tables). The spread is that of whole runs, not of single routes.",
        "Return two dicts: mean = {'DS': ..., 'RC': ..., 'IS': ...} and std with the same keys.",
    ],
    success="A table cell: the score of a whole benchmark run, averaged over repeated runs, with the spread "
            "between runs - how this course reads '51.6 ± 3.4' in the paper's tables (the paper does not say).",
    reference=metrics.aggregate,
)
def _check_table_row(fn):
    cases = [(_results(1, (0, 1, 2), 8), "3 seeds x 8 routes"),
             (_results(2, (3, 7, 11, 5), 5, drop_last=True), "4 seeds x 5 routes, one route missing")]
    for results, label in cases:
        what = f"table_row(results) on {label}"
        out = call(fn, [dict(r) for r in results], what=what)
        expect_type(out, tuple, what, "Return the pair (mean, std), two dicts keyed 'DS', 'RC', 'IS'.")
        expect(len(out) == 2 and all(isinstance(d, dict) for d in out), "wrong_type",
               f"{what} should return (mean, std): two dicts keyed 'DS', 'RC', 'IS'.")
        mean, std = out
        missing = [k for k in SCORES if k not in mean or k not in std]
        expect(not missing, "wrong_values", f"{what}: the key(s) {', '.join(missing)} are missing.")
        try:
            got = np.array([float(mean[k]) for k in SCORES] + [float(std[k]) for k in SCORES])
        except (TypeError, ValueError):
            raise CheckFailure("wrong_type", f"{what}: every value should be one number.") from None
        diagnoses = [
            Diagnosis("your std is over all routes: the table's spread is between runs - the std over seeds of "
                      "each seed's mean.", variant=_row(results, "std_over_routes"), atol=1e-6),
            Diagnosis("your std uses ddof=1 (the sample std): the library's tables use np.std's default, ddof=0.",
                      variant=_row(results, "ddof1"), atol=1e-6),
            Diagnosis("your mean pools all routes: average within each seed first, then over seeds (they differ "
                      "when a seed has fewer routes).", variant=_row(results, "pooled_mean"), atol=1e-6),
            Diagnosis("your DS is mean RC x mean IS: average the per-route DS.",
                      variant=_row(results, "ds_product"), atol=1e-6),
            Diagnosis("your std is the variance (np.var): the table's spread is np.std, in the units of the score.",
                      variant=_row(results, "variance"), atol=1e-6),
            Diagnosis("the results are not sorted by seed (a parallel run writes them route by route): group them "
                      "by r['seed'], not by their position in the list.", variant=_row(results, "by_position"),
                      atol=1e-6),
        ]
        expect_array(got, _row(results), f"{what}: [mean DS, RC, IS, std DS, RC, IS]", atol=1e-6,
                     axes=("value",), diagnoses=diagnoses)


# ---------------------------------------------------------------- task 2
LAYOUT = {  # the layout of a small model: a 3 x 4 front grid, 2 x 2 side grids, a 2 x 3 LiDAR grid
    "front": {"start": 0, "stop": 13, "grid": (3, 4), "global": 12},
    "left": {"start": 13, "stop": 18, "grid": (2, 2), "global": 17},
    "right": {"start": 18, "stop": 23, "grid": (2, 2), "global": 22},
    "lidar": {"start": 23, "stop": 30, "grid": (2, 3), "global": 29},
}


def _attention(seed: int, q: int = 9) -> np.ndarray:
    rng = np.random.default_rng(seed)
    att = rng.random((q, 30)) ** 3
    return att / att.sum(axis=1, keepdims=True)


@lesson.exercise(
    "view_attention", task=2,
    hints=[
        "The view's cell tokens are attention columns start .. start + h * w - 1 (token_layout[view]['start'], "
        "['grid'] = (h, w)); the view's global token comes right after them and is not a cell.",
        "Take the rows of the chosen queries, attention[queries][:, start:start + h * w], and average over the "
        "queries (axis 0).",
        "The cells are row-major (row 0 = top of the image): .reshape(h, w). Do not renormalise: the sum of the "
        "map is the share of attention the view gets.",
    ],
    success="Each density-map query's attention, folded back onto a view's feature grid: the paper's Fig. 3(b) "
            "- which part of which camera a cell of the BEV map looked at.",
    reference=viz.view_attention,
)
def _check_view_attention(fn):
    for seed, view, queries in ((1, "front", [0, 3, 4]), (2, "left", [2]), (3, "lidar", [1, 5, 6, 8])):
        att = _attention(seed)
        what = f"view_attention(attention, layout, {view!r}, {queries})"
        got = call(fn, att, LAYOUT, view, list(queries), what=what)
        want = viz.view_attention(att, LAYOUT, view, queries)
        lay = LAYOUT[view]
        h, w = lay["grid"]
        cells = att[queries, lay["start"]: lay["start"] + h * w]
        diagnoses = [
            Diagnosis("the map is transposed: the tokens are row-major, reshape(h, w) with h rows.",
                      variant=cells.mean(0).reshape(w, h)),
            Diagnosis("the cells are in column-major order: the tokens are row-major, reshape(h, w).",
                      variant=cells.mean(0).reshape(w, h).T),
            Diagnosis("you summed over the queries: average them (np.mean over axis 0).",
                      variant=cells.sum(0).reshape(h, w)),
            Diagnosis("you average over every query; only the given ones count: attention[queries].",
                      variant=att[:, lay["start"]: lay["start"] + h * w].mean(0).reshape(h, w)),
            Diagnosis("you renormalised the map to sum 1: keep the raw weights, whose sum is the view's share.",
                      variant=(cells.mean(0) / cells.mean(0).sum()).reshape(h, w)),
            Diagnosis("the map is shifted by one token: the cells start at token_layout[view]['start'] and the "
                      "global token comes after them.",
                      variant=att[queries, lay["start"] + 1: lay["start"] + 1 + h * w].mean(0).reshape(h, w)),
        ]
        expect_array(got, want, what, atol=1e-9, axes=("row", "column"), diagnoses=diagnoses)
