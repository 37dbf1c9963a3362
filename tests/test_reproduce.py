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
                         command="reproduce --fast (test)", committed=root / "committed")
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
    # the fine-tuned protocol: every variant from the shipped weights, the full model loading all of them
    trained = doc["trained"]
    assert trained["full"]["init"]["kept_initialised"] == [] and trained["full"]["init"]["dropped"] == 0
    assert trained["F"]["init"]["dropped_modules"] == ["lidar_backbone", "lidar_proj"]
    assert trained["no-embedding"]["init"]["dropped_modules"] == ["sensor_embedding"]
    assert trained["concat"]["init"]["kept_initialised"] == ["sensor_embedding.weight"]
    assert doc["protocol"].startswith("fine-tuned: every variant 2 steps")
    # every finished job is in the committed results too, keyed as in the cache
    committed = sorted(p.relative_to(root / "committed").as_posix() for p in (root / "committed").rglob("*.json"))
    assert len(committed) == plan["jobs"] and sum(p.startswith("train/") for p in committed) == len(R.VARIANTS)
    md = (root / "results" / "ablations.md").read_text()
    assert "| F+Li |" in md and "(47.2)" in md and "Concatenated input" in md and "claims" in md
    assert "Protocol, fine-tuned" in md and "| F | checkpoint: " in md and "lidar_backbone/lidar_proj dropped" in md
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
    # (committed results elsewhere, empty: only the cache counts, and the run fills them from it)
    again = R.reproduce(out=root / "results", cache=root / "cache", fast=True, workers=1, progress=False,
                        command="reproduce --fast (test)", committed=root / "committed-again")
    assert again["plan"]["cached"] == again["plan"]["jobs"] - 2 and again["plan"]["committed"] == 0
    assert len(list((root / "committed-again").rglob("*.json"))) == again["plan"]["jobs"]
    after = json.loads((root / "results" / "ablations.json").read_text())
    strip = {"wall_s"}   # the same seed drives the same route: only the wall time differs
    for name in before["rows"]:
        a = [{k: v for k, v in r.items() if k not in strip} for r in before["rows"][name]["results"]]
        b = [{k: v for k, v in r.items() if k not in strip} for r in after["rows"][name]["results"]]
        assert a == b, name


@needs_sample
def test_a_plan_cut_short_continues_from_committed_results_in_a_fresh_cache(fast_run, tmp_path, capsys):
    """A later checkout has the committed results of a run killed after F+Li and one of F's drives: it runs
    F's other drive only, training F again (checkpoints are not committed) to the same weights, and says so
    when they are not the weights that drove the committed drive."""
    import shutil

    root, _ = fast_run
    plan = R.make_plan(R.FAST, root / "cache", R.ROWS[:2], sweep=False, committed=root / "committed")
    f_drives = plan.ablations["F"]
    for job in [*plan.trains.values(), *plan.ablations["F+Li"], f_drives[0]]:
        target = tmp_path / "committed" / job.committed.relative_to(root / "committed")
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(job.committed, target)
    # as if F had trained to other weights in the run that drove its committed drive
    f_train = plan.trains["F"].committed.relative_to(root / "committed")
    entry = json.loads((tmp_path / "committed" / f_train).read_text())
    (tmp_path / "committed" / f_train).write_text(json.dumps(dict(entry, result=dict(entry["result"],
                                                                                      weights_sha256="0" * 16))))
    kw = dict(out=tmp_path / "results", cache=tmp_path / "cache", fast=True, workers=1, progress=False,
              rows=["F", "F+Li"], sweep=False, committed=tmp_path / "committed", command="reproduce (test)")
    ahead = R.reproduce(plan_only=True, **kw)["plan"]
    assert ahead["rows"] == {"F": {"jobs": 3, "done": 1}, "F+Li": {"jobs": 3, "done": 3}}
    assert ahead["committed"] == 4 and ahead["cached"] == 0   # F's training is not done: its checkpoint is gone
    assert "F       1/3 jobs done" in capsys.readouterr().err
    R.reproduce(**kw)
    ran = sorted([*(p.name for p in (tmp_path / "cache" / "eval").glob("*.json")),
                  *(p.parent.name for p in (tmp_path / "cache" / "train").glob("*/job.json"))])
    assert ran == sorted([f_drives[1].path.name, plan.trains["F"].path.parent.name])
    before, again = (json.loads((base / "committed" / f_train).read_text()) for base in (root, tmp_path))
    assert again["result"]["weights_sha256"] == before["result"]["weights_sha256"]   # seeded: the same weights
    assert "F trained again (its checkpoint is not committed) gives other weights" in capsys.readouterr().err
    doc = json.loads((tmp_path / "results" / "ablations.json").read_text())
    full = json.loads((root / "results" / "ablations.json").read_text())
    for name in ("F", "F+Li"):
        strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in doc["rows"][name]["results"]]
        assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in full["rows"][name]["results"]]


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


def test_the_fine_tuned_protocol_starts_every_variant_from_the_shipped_checkpoint(tmp_path, monkeypatch):
    from interfuser_lite.data import sha256_file
    from interfuser_lite.model import PRETRAINED_PATH, load_checkpoint
    from interfuser_lite.training.config import TrainConfig, model_config_for

    assert R.REPO / R.PRETRAINED == PRETRAINED_PATH
    tuned, scratch = R.make_plan(R.FULL, tmp_path), R.make_plan(R.FULL_SCRATCH, tmp_path)
    for job in tuned.trains.values():
        assert job.spec["init"] == {"checkpoint": R.PRETRAINED, "sha256": sha256_file(PRETRAINED_PATH)}
        assert job.spec["train"]["max_steps"] == R.FINE_TUNE_STEPS and job.spec["train"]["lr"] == R.FINE_TUNE_LR
    assert all(j.spec["init"] is None and j.spec["train"]["max_steps"] == 3000 for j in scratch.trains.values())
    # the control is the shipped model itself, trained on: its config is the checkpoint's, every tensor loads
    full = tuned.trains["full"].spec
    cfg = model_config_for(TrainConfig(**full["train"], model_overrides=full["overrides"]))
    assert cfg == load_checkpoint(PRETRAINED_PATH).cfg
    keys = {j.path for j in tuned.jobs()}
    assert not keys & {j.path for j in scratch.jobs() if j.kind == "train"}
    # other shipped weights: other models, other drives (the sweep's shipped-model drives too)
    monkeypatch.setattr("interfuser_lite.data.sha256_file", lambda path: "f" * 64)
    assert not keys & {j.path for j in R.make_plan(R.FULL, tmp_path).jobs() if j.spec.get("agent") != "oracle"}


def test_plan_prints_both_protocols_costs_and_each_rows_progress(tmp_path, capsys):
    kw = dict(cache=tmp_path / "cache", committed=tmp_path / "committed", plan_only=True, progress=False, sweep=False)
    plan = R.reproduce(**kw)["plan"]
    err = capsys.readouterr().err
    assert plan["protocol"] == "fine-tuned" and plan["other_protocol"] == "from scratch"
    assert 0 < plan["estimate_h"] < plan["other_estimate_h"]
    line = next(x for x in err.splitlines() if x.startswith("reproduce: protocol"))
    assert (f"fine-tuned: every variant {R.FINE_TUNE_STEPS} steps" in line and "the other, --from-scratch" in line
            and "3000 steps at lr 0.001 from initialisation" in line)
    routes = len(P._route_names(R.FULL))
    assert plan["rows"]["F+Li"] == {"jobs": 1 + 3 * routes, "done": 0} and len(plan["rows"]) == len(R.ROWS)
    assert f"  F+Li                  0/{1 + 3 * routes} jobs done" in err
    R.reproduce(from_scratch=True, **kw)
    assert "protocol from scratch" in (err := capsys.readouterr().err) and "the other, the default (fine-tuned" in err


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
