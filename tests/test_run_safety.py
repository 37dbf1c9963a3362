"""No command destroys a user's run or results (issue 28): each wrong input or interruption ends in
one line, and every file already there keeps its bytes (sha256 before and after)."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from interfuser_lite import atomic
from interfuser_lite.__main__ import main
from interfuser_lite.training import cli, recipe, state
from interfuser_lite.training import trainer as T

sys.path.insert(0, str(Path(__file__).parent))
from test_train import SyntheticDataset, tiny_config  # noqa: E402

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "datasets" / "sample"
needs_sample = pytest.mark.skipif(not (SAMPLE / "manifest.json").exists(), reason="the committed sample is not there")


def snapshot(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under root (the folder's whole state)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture
def finished_run(tmp_path) -> Path:
    """A tiny run of 2 steps in tmp_path/run (every file a run writes)."""
    T.train(tiny_config(tmp_path, max_steps=2), SyntheticDataset(8), SyntheticDataset(4, seed=1))
    return tmp_path / "run"


# ----------------------------------------------------------------------------- the run folder
def test_train_without_resume_refuses_a_folder_that_holds_a_run(finished_run, tmp_path, capsys):
    before = snapshot(tmp_path)
    with pytest.raises(ValueError, match=r"holds a run \(step 2\); resume it with --resume.*--force") as err:
        T.train(tiny_config(tmp_path, max_steps=2), SyntheticDataset(8))
    assert ".bak-<time>" in str(err.value)
    assert snapshot(tmp_path) == before
    # the CLI: the same refusal in one line, before any data is read (--data need not even exist)
    assert main(["train", "--data", str(tmp_path / "nothing"), "--out", str(finished_run)]) == 2
    assert "holds a run (step 2)" in one_line_error(capsys)
    assert snapshot(tmp_path) == before
    # a folder with only a log (a run stopped before its first checkpoint) is a run too
    (tmp_path / "early").mkdir()
    (tmp_path / "early" / "log.txt").write_text("start\n")
    with pytest.raises(ValueError, match=r"holds a run \(no checkpoint\)"):
        T.train(tiny_config(tmp_path, out=str(tmp_path / "early")), SyntheticDataset(8))


def test_force_moves_the_old_run_aside_byte_for_byte(finished_run, tmp_path):
    before = snapshot(finished_run)
    T.train(tiny_config(tmp_path, max_steps=1, force=True), SyntheticDataset(8))
    (backup,) = tmp_path.glob("run.bak-*")
    assert snapshot(backup) == before                     # the old run, every file, unchanged
    assert torch.load(finished_run / "last.pt", weights_only=True)["step"] == 1   # the new run
    assert f"is now in {backup}" in (finished_run / "log.txt").read_text()
    assert "start" in (backup / "log.txt").read_text() and "--force" not in (backup / "log.txt").read_text()


def test_resume_continues_the_run_it_finds(finished_run, tmp_path):
    result = T.train(tiny_config(tmp_path, epochs=2, resume=True), SyntheticDataset(8))
    assert result["steps"] == 4 and not list(tmp_path.glob("run.bak-*"))


def test_a_second_train_into_the_same_out_fails_at_once(finished_run, tmp_path, capsys):
    with atomic.folder_lock(finished_run, "train --out run (the first)"):
        before = snapshot(tmp_path)
        t0 = time.perf_counter()
        for resume in (False, True):
            with pytest.raises(atomic.FolderBusy, match=r"train --out run \(the first\).*is writing to"):
                T.train(tiny_config(tmp_path, max_steps=4, resume=resume), SyntheticDataset(8))
        assert main(["train", "--data", str(SAMPLE), "--out", str(finished_run), "--resume"]) == 2
        assert "is writing to" in one_line_error(capsys)
        assert time.perf_counter() - t0 < 10 and snapshot(tmp_path) == before


@pytest.mark.parametrize("argv, flag", [
    (["--batch-size", "0"], "--batch-size 0"),
    (["--lr", "nan"], "--lr nan"),
    (["--lr", "inf"], "--lr inf"),
    (["--epochs", "0"], "--epochs 0"),
    (["--grad-clip", "-1"], "--grad-clip -1"),
    (["--night-augment", "2"], "--night-augment 2"),
    (["--goal-lookahead-m", "nan"], "--goal-lookahead-m nan"),
])
def test_bad_numbers_are_refused_before_anything_is_written(argv, flag, tmp_path, capsys):
    assert main(["train", "--data", str(SAMPLE), "--out", str(tmp_path / "run"), *argv]) == 2
    assert one_line_error(capsys).startswith(f"error: {flag}: must be")
    assert list(tmp_path.iterdir()) == []   # no empty run folder left


def test_out_that_is_a_file_is_one_line_and_the_file_is_kept(tmp_path, capsys):
    target = tmp_path / "notes.txt"
    target.write_text("mine\n")
    assert main(["train", "--data", str(SAMPLE), "--out", str(target)]) == 2
    assert "is a file, not a folder" in one_line_error(capsys)
    assert main(["train", "--data", str(SAMPLE), "--out", str(target / "run")]) == 2
    assert "is a file, not a folder" in one_line_error(capsys)
    assert target.read_text() == "mine\n" and [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@needs_sample
def test_a_corrupt_validation_shard_is_found_before_the_first_step(tmp_path, capsys, monkeypatch):
    val = tmp_path / "val"
    shutil.copytree(SAMPLE, val)
    shard = val / "shard-00002.npz"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    before = snapshot(tmp_path)

    def no_step(*args, **kw):
        raise AssertionError("a training step ran before the validation set was verified")

    monkeypatch.setattr(T, "train_step", no_step)
    out = tmp_path / "run"
    assert main(["train", "--data", str(SAMPLE), "--val", str(val), "--out", str(out), "--workers", "0",
                 "--batch-size", "4"]) == 2
    err = one_line_error(capsys)
    assert err.startswith(f"error: --val {val}: shard") and "shard-00002.npz is corrupt" in err \
        and "python -m interfuser_lite" in err   # the command that repairs it
    assert snapshot(tmp_path) == before and not out.exists()
    # a validation set whose generate was stopped (complete: false): refused before the first step too
    shutil.copy(SAMPLE / "shard-00002.npz", shard)
    manifest = json.loads((val / "manifest.json").read_text())
    (val / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    before = snapshot(tmp_path)
    assert main(["train", "--data", str(SAMPLE), "--val", str(val), "--out", str(out), "--workers", "0",
                 "--batch-size", "4"]) == 2
    assert "incomplete" in one_line_error(capsys)
    assert snapshot(tmp_path) == before and not out.exists()


# ----------------------------------------------------------------------------- stopping a run
def test_a_loss_that_turns_nan_stops_the_run_and_keeps_the_last_good_checkpoint(finished_run, tmp_path,
                                                                                  monkeypatch):
    kept = {name: digest for name, digest in snapshot(finished_run).items()
            if name in ("last.pt", "best.pt", "model.pt", "metrics.json")}
    real = recipe.total_loss
    calls = {"n": 0}

    def turns_nan(*args):
        loss, parts = real(*args)
        calls["n"] += 1
        if calls["n"] == 2:   # the resumed run's second step: step 4
            loss, parts = loss * float("nan"), {**parts, "total": float("nan")}
        return loss, parts

    monkeypatch.setattr(recipe, "total_loss", turns_nan)
    with pytest.raises(ValueError) as err:
        T.train(tiny_config(tmp_path, epochs=3, max_steps=6, resume=True), SyntheticDataset(8))
    message = str(err.value)
    assert message.startswith("the training loss is nan") and "at step 4" in message
    assert f"the last good checkpoint is {finished_run / 'last.pt'} (step 2)" in message and "--lr" in message
    after = snapshot(finished_run)
    assert {name: after[name] for name in kept} == kept   # the checkpoints and metrics keep their bytes
    assert message in (finished_run / "log.txt").read_text()
    weights = torch.load(finished_run / "last.pt", weights_only=True)["model"]
    assert all(torch.isfinite(v).all() for v in weights.values() if v.is_floating_point())


def test_ctrl_c_finishes_the_step_saves_it_and_resume_ends_where_a_straight_run_does(tmp_path, monkeypatch):
    data = SyntheticDataset(12)
    handler = signal.getsignal(signal.SIGINT)
    straight = T.train(tiny_config(tmp_path / "a", epochs=2), data)
    real = T.train_step
    calls = {"n": 0}

    def interrupted_step(*args):
        calls["n"] += 1
        if calls["n"] == 2:   # Ctrl-C in the middle of step 2: the handler only marks it
            os.kill(os.getpid(), signal.SIGINT)
        return real(*args)

    monkeypatch.setattr(T, "train_step", interrupted_step)
    with pytest.raises(state.TrainingStopped,
                       match=r"stopped at step 2 .*last\.pt saved\); resume with --resume") as err:
        T.train(tiny_config(tmp_path / "b", epochs=2), data)
    assert err.value.step == 2
    run = tmp_path / "b" / "run"
    assert torch.load(run / "last.pt", weights_only=True)["step"] == 2
    assert signal.getsignal(signal.SIGINT) is handler   # Ctrl-C's usual meaning is back
    monkeypatch.setattr(T, "train_step", real)
    resumed = T.train(tiny_config(tmp_path / "b", epochs=2, resume=True), data)
    assert resumed["steps"] == straight["steps"] == 6
    a = torch.load(tmp_path / "a" / "run" / "last.pt", weights_only=True)["model"]
    b = torch.load(run / "last.pt", weights_only=True)["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)


@needs_sample
def test_ctrl_c_on_the_cli_says_where_to_resume_and_exits_130(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "interfuser_lite", "train", "--data", str(SAMPLE), "--out", str(out),
           "--max-steps", "10000", "--batch-size", "4", "--workers", "0", "--threads", "1", "--log-every", "1"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, INTERFUSER_FAST="0"))
    deadline = time.time() + 120
    while time.time() < deadline and "start:" not in ((out / "log.txt").read_text() if (out / "log.txt").exists()
                                                      else ""):
        time.sleep(0.2)
    time.sleep(2.0)   # a few steps in
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    line = err.strip().splitlines()[-1]
    assert line.startswith("stopped at step ") and "resume with --resume" in line and "Traceback" not in err
    step = int(line.split()[3])
    assert step >= 1 and torch.load(out / "last.pt", weights_only=True)["step"] == step


# ----------------------------------------------------------------------------- validate
@needs_sample
def test_validate_checks_its_out_folder_before_the_work(tmp_path, capsys, monkeypatch):
    def no_work(*args, **kw):
        raise AssertionError("validated before checking --out")

    monkeypatch.setattr(cli, "validate_checkpoint", no_work)
    missing = tmp_path / "missing" / "dir" / "x.json"
    assert main(["validate", "--data", str(SAMPLE), "--out", str(missing)]) == 2
    assert f"no folder {missing.parent}; create it" in one_line_error(capsys)
    assert main(["validate", "--data", str(SAMPLE), "--out", str(tmp_path)]) == 2
    assert "is a folder" in one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


def test_validate_and_course_help_describe_the_command_with_examples(capsys):
    for argv, words in ((["validate"], ("waypoint L1", "examples:", "python -m interfuser_lite validate --")),
                        (["course"], ("examples:", "python -m interfuser_lite course build",
                                      "python -m interfuser_lite course workspace"))):
        with pytest.raises(SystemExit):
            main([*argv, "--help"])
        text = capsys.readouterr().out
        for word in words:
            assert word in text, f"{argv} --help lacks {word!r}"


def test_the_workspace_names_a_notebook_it_cannot_read_and_keeps_it(tmp_path, capsys):
    lessons, work = tmp_path / "lessons", tmp_path / "work"
    lessons.mkdir()
    (lessons / "01_intro.ipynb").write_text(json.dumps({"cells": [], "nbformat": 4, "nbformat_minor": 5}))
    argv = ["course", "workspace", "--lessons", str(lessons), "--work", str(work)]
    assert main(argv) == 0
    (work / "01_intro.ipynb").write_text('{"cells": [')   # half a notebook: an editor crashed mid-save
    capsys.readouterr()
    before = snapshot(tmp_path)
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"your {work / '01_intro.ipynb'} is not a readable notebook (" in out and "fresh copy" in out
    assert snapshot(tmp_path) == before


# ----------------------------------------------------------------------------- reproduce
def test_reproduce_fast_without_out_keeps_its_toy_tables_out_of_results(tmp_path, monkeypatch):
    from interfuser_lite import reproduce as R

    seen = {}
    monkeypatch.setattr(R, "_reproduce_locked", lambda recipe, out, *rest: seen.update(out=out) or {})
    R.reproduce(fast=True, cache=tmp_path / "cache", progress=False)
    assert seen["out"] == Path(R.FAST_OUT) and "results" not in seen["out"].parts
    R.reproduce(fast=False, cache=tmp_path / "cache", progress=False, plan_only=True)
    assert seen["out"] == Path("results")


def test_a_second_reproduce_on_one_cache_fails_at_once(tmp_path):
    from interfuser_lite import reproduce as R

    cache = tmp_path / "cache"
    cache.mkdir()
    with atomic.folder_lock(cache, "reproduce (the first)"):
        before = snapshot(tmp_path)
        with pytest.raises(atomic.FolderBusy, match=r"reproduce \(the first\)"):
            R.reproduce(fast=True, out=tmp_path / "results", cache=cache, progress=False)
        assert snapshot(tmp_path) == before


def test_the_reproduce_cluster_listens_on_no_non_loopback_address():
    pytest.importorskip("dask.distributed")
    import ipaddress

    import psutil

    from interfuser_lite.reproduce.engine import open_client

    client = open_client(None, 1)
    try:
        me = psutil.Process()
        listening = [c.laddr for p in (me, *me.children(recursive=True)) for c in p.net_connections("inet")
                     if c.status == psutil.CONN_LISTEN]
        port = int(client.dashboard_link.split(":")[2].split("/")[0])
        assert port in {a.port for a in listening}               # the status page is among them
        assert all(ipaddress.ip_address(a.ip).is_loopback for a in listening), listening
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()


# ----------------------------------------------------------------------------- make benchmarks
@pytest.mark.parametrize("name", ["waypoint_split", "traffic_calibration"])
def test_a_benchmark_whose_data_set_is_missing_says_so_and_is_skipped(name, tmp_path, monkeypatch, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    monkeypatch.setattr(bench, "DEFAULT_VAL", tmp_path / "minitown-val")
    bench.main([])
    out = capsys.readouterr().out.strip()
    assert out == f"skipped: needs the data set {tmp_path / 'minitown-val'} (make it with `make data`, or pass " \
                  "--val DIR)"
    with pytest.raises(FileNotFoundError, match="manifest"):   # a --val named by the user that is missing: an error
        bench.main(["--val", str(tmp_path / "named")])


def test_make_benchmarks_runs_every_benchmark_and_fails_when_any_fails(tmp_path):
    """The Makefile's loop with a stand-in interpreter that fails on one benchmark (no benchmark runs)."""
    stamp = tmp_path / "stamp"
    stamp.touch()   # newer than environment.txt: `setup` has nothing to do
    fake = tmp_path / "python"
    fake.write_text('#!/bin/sh\ncase "$1" in *bev.py) exit 1;; esac\necho "ran $1"\n')
    fake.chmod(0o755)
    scripts = sorted(p.name for p in (REPO / "benchmarks").glob("*.py"))
    make = ["make", "--no-print-directory", "benchmarks", f"PY={fake}", f"STAMP={stamp}",
            f"SAMPLE={SAMPLE / 'manifest.json'}"]
    proc = subprocess.run(make, cwd=REPO, capture_output=True, text=True)
    assert proc.returncode != 0 and "benchmarks failed: benchmarks/bev.py" in proc.stdout
    assert [line.split("/")[-1] for line in proc.stdout.splitlines() if line.startswith("ran ")] == \
        [s for s in scripts if s != "bev.py"]   # the ones after the failure ran too
    fake.write_text('#!/bin/sh\necho "ran $1"\n')
    assert subprocess.run(make, cwd=REPO, capture_output=True, text=True).returncode == 0
