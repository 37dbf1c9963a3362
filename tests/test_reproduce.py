"""reproduce.py: the paper's ablations and safety-factor sweep, end to end on the local Dask engine (fast plan)."""
from __future__ import annotations

import json
import os

import pytest

pytest.importorskip("dask.distributed")

from interfuser_lite import reproduce as R  # noqa: E402
from interfuser_lite.reproduce import plan as P  # noqa: E402

SAMPLE = R.REPO / "datasets" / "sample" / "manifest.json"
needs_sample = pytest.mark.skipif(not SAMPLE.exists(), reason="the committed sample data set is not there")


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    """One fast plan, all rows and the sweep, on 2 local worker processes."""
    root = tmp_path_factory.mktemp("reproduce")
    result = R.reproduce(out=root / "results", cache=root / "cache", fast=True, workers=2, progress=False,
                         command="reproduce --fast (test)")
    return root, result


@needs_sample
def test_fast_plan_fills_every_row_and_the_sweep(fast_run):
    root, result = fast_run
    plan = result["plan"]
    assert plan["train_jobs"] == len(R.VARIANTS) and plan["cached"] == 0
    doc = json.loads((root / "results" / "ablations.json").read_text())
    assert doc["format"] == R.FORMAT and doc["code"] == R.code_version()
    assert set(doc["rows"]) == {row.name for row in R.ROWS}
    for name, report in doc["rows"].items():
        assert len(report["results"]) == len(R.FAST.seeds) * R.FAST.max_routes
        assert sorted(report["aggregate"]["per_seed"]) == [str(s) for s in R.FAST.seeds]   # JSON keys
    # the two rows of the full model with the lp controller are one model, one set of drives
    assert doc["rows"]["InterFuser"]["results"] == doc["rows"]["F+LR+Fc+Li"]["results"]
    assert doc["rows"]["No safety contrl"]["controller"] == "none"
    assert set(doc["trained"]) == set(R.VARIANTS) and all(t["steps"] == 2 for t in doc["trained"].values())
    md = (root / "results" / "ablations.md").read_text()
    assert "| F+Li |" in md and "(47.2)" in md and "Concatenated input" in md and "claims" in md
    # every drive carries where its time went, and the tables say it per row
    assert all("time_budget" in r for report in doc["rows"].values() for r in report["results"])
    assert "Where the time goes" in md and md.count("| No safety contrl |") == 2
    assert "collisions: outside the map" in md
    assert all("collisions" in r["time_budget"] for report in doc["rows"].values() for r in report["results"])
    sweep = json.loads((root / "results" / "safety_factor.json").read_text())["sweeps"]
    assert set(sweep) == set(R.SWEEP_PERCEPTIONS)
    assert all(sorted(map(float, s)) == sorted(R.FAST.factors) for s in sweep.values())
    assert (root / "results" / "safety_factor.png").stat().st_size > 10_000


@needs_sample
def test_a_second_run_reuses_every_job_and_a_lost_one_runs_again(fast_run):
    root, _ = fast_run
    before = json.loads((root / "results" / "ablations.json").read_text())
    plan = R.make_plan(R.FAST, root / "cache")
    jobs = plan.jobs()
    assert all(j.result is not None for j in jobs)
    lost, damaged = [j for j in jobs if j.kind == "eval" and j.needs == "F"][:2]
    lost.path.unlink()                      # a run killed before this job finished
    damaged.path.write_text('{"spec": ')    # ... or while its file was written by something else
    again = R.reproduce(out=root / "results", cache=root / "cache", fast=True, workers=1, progress=False,
                        command="reproduce --fast (test)")
    assert again["plan"]["cached"] == again["plan"]["jobs"] - 2
    after = json.loads((root / "results" / "ablations.json").read_text())
    strip = {"wall_s"}   # the same seed drives the same route: only the wall time differs
    for name in before["rows"]:
        a = [{k: v for k, v in r.items() if k not in strip} for r in before["rows"][name]["results"]]
        b = [{k: v for k, v in r.items() if k not in strip} for r in after["rows"][name]["results"]]
        assert a == b, name


@needs_sample
def test_another_code_version_never_uses_the_cache(fast_run, monkeypatch):
    root, _ = fast_run
    monkeypatch.setattr(P, "code_version", lambda stage="eval": "0" * 16)
    plan = R.make_plan(R.FAST, root / "cache")
    assert not any(j.result is not None for j in plan.jobs())


def test_each_stage_is_versioned_by_the_modules_its_jobs_import():
    train, evaluate = R.stage_modules("train"), R.stage_modules("eval")
    assert "training/trainer.py" in train and "training/losses.py" in train
    assert any(f.startswith("model/") for f in train)
    # a controller fix keeps the models
    assert "driving/safety_lp.py" not in train and "driving/safety_controller.py" not in train
    assert {"driving/safety_lp.py", "driving/safety_controller.py", "driving/agent.py", "preprocess.py",
            "bev.py"} <= set(evaluate)
    assert any(f.startswith("sensors/") for f in evaluate) and any(f.startswith("data") for f in train)
    assert not any(f.startswith(("course/", "checks/")) or f == "reproduce.py" for f in train + evaluate)
    v = R.code_version("train")
    assert len(v) == 16 and v == R.code_version("train") != R.code_version("eval")


def test_claims_compare_rows_by_their_spread():
    def row(ds, std, red=0.0):
        return {"aggregate": {"mean": {"DS": ds, "red_light_per_km": red}, "std": {"DS": std, "red_light_per_km": 0}}}

    rows = {"F": row(40, 1), "F+Li": row(50, 1), "F+LR": row(30, 1, red=0.5), "F+LR+Fc": row(31, 5, red=0.1)}
    verdicts = {claim: verdict for claim, verdict, _ in R.claims_table(rows)}
    assert verdicts["LiDAR adds to the front camera"] == "holds"
    assert verdicts["the side views add to the front camera"] == "reversed"
    assert verdicts["the focus view cuts red-light infractions"] == "holds"      # fewer is better
    assert "all four inputs beat F+LR+Li" not in verdicts                          # rows not there
    rows["F+Li"] = row(40.5, 1)
    verdicts = {claim: verdict for claim, verdict, _ in R.claims_table(rows)}
    assert verdicts["LiDAR adds to the front camera"] == "within noise (one std)"


def test_unknown_rows_and_missing_data_are_named():
    with pytest.raises(ValueError, match="unknown rows.*F\\+Li"):
        R.reproduce(rows=["F+Radar"], fast=True, plan_only=True, progress=False)


def test_the_plan_of_the_full_recipe_counts_and_costs_without_running(tmp_path):
    # The full recipe's data sets need not exist: their keys come from the configs they will have.
    plan = R.make_plan(R.FULL, tmp_path)
    routes = len(P._route_names(R.FULL))
    evals = (len(R.ROWS) - 1) * 3 * routes + len(R.SWEEP_PERCEPTIONS) * len(R.FULL.factors) * 3 * routes
    assert len(plan.trains) == len(R.VARIANTS) and len(plan.jobs()) == len(R.VARIANTS) + evals
    assert all(j.spec["train"]["max_steps"] == R.FULL.train["max_steps"] for j in plan.trains.values())
    cost = R.CostModel(R.FULL)
    assert cost.remaining_s(plan.jobs(), 2) == pytest.approx(cost.remaining_s(plan.jobs(), 1) / 2)
    assert os.fspath(tmp_path) in os.fspath(next(iter(plan.trains.values())).path)


def test_a_data_set_not_generated_yet_has_the_key_it_will_have(tmp_path):
    # The plan's cache keys hold the training data's manifest config; before the set exists the
    # plan uses the config generate will write, so the keys do not change when the data arrive.
    from interfuser_lite.data import generate
    from interfuser_lite.data.generation import GenerateConfig

    fields = dict(towns=["town01"], weathers=["clear_noon"], frames=2, seed=3, recovery_noise_hz=0.5,
                  recovery_noise_mode="lapse")
    before = P._data_fingerprint(tmp_path / "set", fields, generated=True)
    generate(GenerateConfig(**fields), tmp_path / "set", workers=1, progress=False)
    assert P._data_fingerprint(tmp_path / "set", fields, generated=True) == before
    with pytest.raises(FileNotFoundError, match="manifest"):   # a committed set that is missing: an error
        P._data_fingerprint(tmp_path / "missing", fields, generated=False)
