"""No data command destroys a data set (issue 28): each wrong input gets one line naming the
folder or option and a fix that works when followed, and leaves every file as it was.

Generation runs on `synthetic_driver` (tests/test_data.py: seeded random arrays of the right
shapes), so every set here is a few frames made in milliseconds; the commands the messages
print are followed through the real command line with `drive_chunk` replaced by it.
"""
from __future__ import annotations

import hashlib
import json
import math
import shlex
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from test_data import cfg, shas, synthetic_driver

from interfuser_lite import atomic, data
from interfuser_lite.__main__ import main
from interfuser_lite.data import config as data_config
from interfuser_lite.data import generation


def tree(folder: Path) -> dict[str, str]:
    """sha256 of every file under `folder`, by relative path ({} when it does not exist)."""
    if not folder.exists():
        return {}
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def one_line_error(capsys) -> str:
    """The single line a refused command printed on stderr."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def follow(command: str, monkeypatch) -> int:
    """Run a printed `python -m interfuser_lite ...` command, the expert replaced by the synthetic driver."""
    monkeypatch.setattr(generation, "drive_chunk", synthetic_driver)
    words = shlex.split(command)
    assert words[:3] == ["python", "-m", "interfuser_lite"], command
    return main(words[3:] + ["--workers", "1"])


@pytest.fixture
def tiny_sample(monkeypatch):
    """The sample's options at a few frames and no raw sensors (`make_sample` and `is_sample_config`
    read `sample_config`), so the sample's own logic runs in milliseconds."""
    small = replace(data_config.sample_config(), frames=7, raw=False, compress_level=0, max_chunk_frames=4)
    for module in (generation, data_config):   # make_sample's module and is_sample_config's
        monkeypatch.setattr(module, "sample_config", lambda: small)
    return small


def made_by_older_code(monkeypatch, fn, *args, **kw):
    """Call fn with another code fingerprint, as an older version of the code would have."""
    real = generation.code_fingerprint
    monkeypatch.setattr(generation, "code_fingerprint", lambda: "0123456789abcdef")
    try:
        return fn(*args, **kw)
    finally:
        monkeypatch.setattr(generation, "code_fingerprint", real)


# ----------------------------------------------------------------------------- item 1: sample
def test_sample_refuses_a_generate_set_and_leaves_it_as_it_was(tmp_path, capsys, tiny_sample):
    out = tmp_path / "ds"
    data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    before = tree(out)
    assert main(["sample", "--out", str(out)]) == 2
    line = one_line_error(capsys)
    assert f"{out} holds another data set, not the sample" in line and "choose another --out" in line
    assert "generate --towns town01,town02 --weathers clear_noon,rain --frames 15" in line   # what made it
    assert tree(out) == before


def test_sample_refuses_a_folder_of_other_files(tmp_path, capsys, tiny_sample):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "results.tmp").write_text("a file of mine that ends in .tmp")
    before = tree(out)
    assert main(["sample", "--out", str(out)]) == 2
    line = one_line_error(capsys)
    assert f"--out {out} is not empty and holds no data set (notes.txt, results.tmp)" in line
    assert tree(out) == before


def test_sample_refuses_a_generate_set_with_a_damaged_manifest(tmp_path, capsys, tiny_sample):
    out = tmp_path / "ds"
    data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    (out / data.MANIFEST).write_text("{")
    before = tree(out)
    assert main(["sample", "--out", str(out)]) == 2
    line = one_line_error(capsys)
    assert "was generated with another config" in line and "--frames 15 --seed 0" in line   # the shards say so
    assert tree(out) == before


def test_sample_waits_for_the_lock_before_it_looks_at_anything(tmp_path, capsys, tiny_sample, monkeypatch):
    out = tmp_path / "s"
    made_by_older_code(monkeypatch, data.make_sample, out, driver=synthetic_driver, progress=False)
    before = tree(out)
    with atomic.folder_lock(out, "generate --out s"):   # a generate writing the folder at the time
        assert main(["sample", "--out", str(out)]) == 2
        assert "`generate --out s` (pid" in one_line_error(capsys)
        assert {k: v for k, v in tree(out).items() if k != atomic.LOCK_FILE} == before   # nothing removed


def test_a_sample_of_older_code_is_regenerated_in_place(tmp_path, capsys, tiny_sample, monkeypatch):
    # The committed sample's update path (`make lab` / `make test` make it when it is missing).
    out = tmp_path / "s"
    old = made_by_older_code(monkeypatch, data.make_sample, out, driver=synthetic_driver, progress=False)
    assert old["config"]["code"] == "0123456789abcdef"
    capsys.readouterr()
    m = data.make_sample(out, driver=synthetic_driver, progress=False)
    names = ", ".join(s["file"] for s in old["shards"])
    assert (f"{out} is a sample made by another version of the code: regenerating it (removing manifest.json "
            f"and {len(old['shards'])} shard(s): {names})") in capsys.readouterr().out
    assert m["complete"] and m["config"] == asdict(replace(tiny_sample, code=data.code_fingerprint()))
    again = tree(out)
    assert data.make_sample(out, driver=synthetic_driver, progress=False) == m   # up to date: verified, kept
    assert tree(out) == again


# ----------------------------------------------------------------------------- --out is a file
@pytest.mark.parametrize("command", [["generate", "--towns", "town01", "--frames", "2"], ["sample"]])
def test_out_that_is_a_file_is_refused(tmp_path, capsys, command):
    out = tmp_path / "report.json"
    out.write_text("{}")
    assert main([*command, "--out", str(out)]) == 2
    assert f"--out {out} is a file, not a folder" in one_line_error(capsys)
    assert out.read_text() == "{}"


def test_generate_refuses_a_folder_of_other_files(tmp_path, capsys):
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tmp").write_text("mine")      # a name generate's clean-up of partial files once matched
    (out / "shard-00000.npz.part").write_bytes(b"a partial shard of a killed run")
    before = tree(out)
    with pytest.raises(ValueError, match=rf"--out {out} is not empty and holds no data set \(thesis.tmp\)"):
        data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    assert tree(out) == before


# ----------------------------------------------------------------------------- item 3: rebuilding a manifest
def lapse_cfg(**kw) -> data.GenerateConfig:
    return cfg(recovery_noise_hz=0.5, recovery_noise_mode="lapse", goal_lookahead_m=4.0, **kw)


def test_a_damaged_manifest_is_not_rebuilt_from_shards_of_other_options(tmp_path, capsys, monkeypatch):
    out = tmp_path / "lapse"
    ref = data.generate(lapse_cfg(), out, driver=synthetic_driver, progress=False)
    (out / data.MANIFEST).write_text((out / data.MANIFEST).read_text()[:200])    # a damaged manifest
    before = tree(out)
    # The same command without the recovery flags: the shards prove they are another data set.
    with pytest.raises(ValueError, match="another config") as err:
        data.generate(cfg(), out, resume=True, driver=synthetic_driver, progress=False)
    msg = str(err.value)
    assert "'recovery_noise_hz': (0.5, 0.0)" in msg and "'recovery_noise_mode': ('lapse', 'offset')" in msg
    assert tree(out) == before                                                    # nothing renamed or rewritten
    command = msg.split("use its own options: ")[1].split(", or choose")[0]
    assert "--recovery-noise-hz 0.5 --recovery-noise-mode lapse --goal-lookahead-m 4.0" in command
    assert follow(command, monkeypatch) == 0                                      # following it repairs the set
    assert shas(data.load_manifest(out)) == shas(ref) and data.load_manifest(out)["complete"]
    assert f"rebuilt from the {len(ref['shards'])} shard(s)" in capsys.readouterr().out


def test_an_intact_manifest_of_other_options_names_the_command_that_continues_it(tmp_path, monkeypatch):
    out = tmp_path / "lapse"
    data.generate(lapse_cfg(), out, driver=synthetic_driver, progress=False)
    before = tree(out)
    with pytest.raises(ValueError, match="another config") as err:
        data.generate(cfg(), out, resume=True, driver=synthetic_driver, progress=False)
    assert tree(out) == before
    assert follow(str(err.value).split("use its own options: ")[1].split(", or choose")[0], monkeypatch) == 0
    assert tree(out) == before                                                    # verified, kept


def test_shards_that_record_no_config_are_not_adopted(tmp_path):
    out = tmp_path / "old"
    m = data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    arrays = data.read_shard(out / m["shards"][0]["file"])
    del arrays["config"]                                                          # a shard of older code
    data.write_shard(out / m["shards"][0]["file"], arrays)
    (out / data.MANIFEST).write_text("garbage{")
    before = tree(out)
    with pytest.raises(ValueError, match=r"shard-00000.npz records no config .* cannot be proven"):
        data.generate(cfg(), out, resume=True, driver=synthetic_driver, progress=False)
    assert tree(out) == before


def test_a_lost_manifest_needs_resume_and_is_rebuilt_from_the_shards(tmp_path):
    out = tmp_path / "ds"
    ref = data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    (out / data.MANIFEST).unlink()
    before = tree(out)
    with pytest.raises(ValueError, match=rf"holds {len(ref['shards'])} shard\(s\) but no manifest.json; pass --resume"):
        data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    assert tree(out) == before
    calls = []

    def counting(c, chunk):
        calls.append(chunk.index)
        return synthetic_driver(c, chunk)

    m = data.generate(cfg(), out, resume=True, driver=counting, progress=False)
    assert shas(m) == shas(ref) and calls == []                                   # every shard adopted


def test_a_second_damage_keeps_the_first_backup(tmp_path):
    out = tmp_path / "ds"
    data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    for text in ("first damage", "second damage"):
        (out / data.MANIFEST).write_text(text)
        data.generate(cfg(), out, resume=True, driver=synthetic_driver, progress=False)
    assert (out / "manifest.json.damaged").read_text() == "first damage"
    assert (out / "manifest.json.damaged-1").read_text() == "second damage"


def test_every_shard_carries_its_config():
    c = lapse_cfg()
    shard = generation._run_chunk(c, data.chunk_plan(c, 0, data.route_list(c)), "/tmp", synthetic_driver)[1]
    try:
        got = json.loads(str(data.read_shard(shard)["config"]))
    finally:
        Path(shard).unlink()
    assert got == {k: v for k, v in asdict(c).items() if k != "code"} and got["recovery_noise_mode"] == "lapse"


# ----------------------------------------------------------------------------- item 6: a killed generate
class Killed(Exception):
    pass


def driver_killed_at_chunk_2(c, chunk):
    if chunk.index == 2:
        raise Killed   # the run stops here, as a kill -9 would (the manifest lists shards 0 and 1)
    return synthetic_driver(c, chunk)


def test_a_half_made_set_is_refused_by_its_readers_with_the_command_that_finishes_it(tmp_path, monkeypatch):
    ref = data.generate(cfg(), tmp_path / "ref", driver=synthetic_driver, progress=False)
    out = tmp_path / "ds"
    with pytest.raises(Killed):
        data.generate(cfg(), out, driver=driver_killed_at_chunk_2, progress=False)
    assert not data.load_manifest(out)["complete"]
    before = tree(out)
    for read in (data.MinitownDataset, data.summarize, lambda root: data.load_frame(root, 0)):
        with pytest.raises(ValueError, match=rf"{out} is incomplete \(\d+ of 15 frames") as err:
            read(out)
    assert tree(out) == before
    command = str(err.value).split("finish it with: ")[1]
    assert command.endswith(f"--out {out} --resume")
    assert follow(command, monkeypatch) == 0
    assert shas(data.load_manifest(out)) == shas(ref) and len(data.MinitownDataset(out)) == 15


# ----------------------------------------------------------------------------- item 7: the repair command
def test_the_repair_command_for_a_broken_shard_carries_every_option(tmp_path, monkeypatch):
    ref = data.generate(lapse_cfg(), tmp_path / "ref", driver=synthetic_driver, progress=False)
    out = tmp_path / "ds"
    data.generate(lapse_cfg(), out, driver=synthetic_driver, progress=False)
    broken = out / ref["shards"][1]["file"]
    broken.write_bytes(broken.read_bytes()[:1000])
    ds = data.MinitownDataset(out, split="val")
    with pytest.raises(ValueError, match="corrupt or truncated") as err:
        ds[int(ds.offsets[1])]
    command = str(err.value).split("with: ")[1]
    assert command == (f"python -m interfuser_lite generate --towns town01,town02 --weathers clear_noon,rain "
                       f"--frames 15 --seed 0 --preset lite --recovery-noise-hz 0.5 --recovery-noise-mode lapse "
                       f"--goal-lookahead-m 4.0 --out {out} --resume")
    assert follow(command, monkeypatch) == 0
    assert tree(out) == tree(tmp_path / "ref")                                     # byte for byte


def test_the_repair_command_of_options_the_command_line_lacks_is_a_python_call(tmp_path):
    c = cfg(raw=True, raw_every=3)
    command = data.repair_command(tmp_path / "ds", asdict(c))
    assert command.startswith('python -c "from interfuser_lite.data import GenerateConfig, generate; ')
    call = shlex.split(command)[2]
    # The call is what generate would be given: follow it with the synthetic driver.
    exec(call.replace("resume=True)", "resume=True, driver=synthetic_driver, progress=False)"),
         {"synthetic_driver": synthetic_driver})
    assert data.load_manifest(tmp_path / "ds")["config"] == asdict(replace(c, code=data.code_fingerprint()))


def test_the_sample_is_repaired_by_sample(tmp_path, tiny_sample):
    want = f"python -m interfuser_lite sample --out {tmp_path / 'x'}"
    assert data.repair_command(tmp_path / "x", asdict(tiny_sample)) == want
    assert not data.is_sample_config(asdict(cfg()))


# ----------------------------------------------------------------------------- item 8: NaN options
@pytest.mark.parametrize("option,value", [("--recovery-noise-hz", "nan"), ("--recovery-noise-hz", "inf"),
                                          ("--recovery-noise-hz", "-1"), ("--goal-lookahead-m", "nan"),
                                          ("--goal-lookahead-m", "-inf"), ("--workers", "0")])
def test_bad_numbers_are_refused_before_anything_is_written(tmp_path, capsys, option, value):
    out = tmp_path / "ds"
    assert main(["generate", "--towns", "town01", "--frames", "2", "--out", str(out), f"{option}={value}"]) == 2
    line = one_line_error(capsys)
    assert option in line and ("finite number >= 0" in line or ">= 1, got 0" in line)
    assert not out.exists()


def test_a_manifest_is_always_json():
    with pytest.raises(ValueError, match="Out of range float"):
        data.write_manifest("/nonexistent/manifest.json", {"config": {"recovery_noise_hz": math.nan}})
    with pytest.raises(ValueError, match="--recovery-noise-hz must be a finite number"):
        data.check_config(cfg(recovery_noise_hz=float("nan")))


# ----------------------------------------------------------------------------- item 9: the paper preset
def test_the_paper_preset_makes_paper_sized_frames(tmp_path):
    # The real expert, sensors and labels at the paper's 800x600 cameras: two frames of one route run.
    c = data.GenerateConfig(towns=["town01"], weathers=["clear_noon"], frames=2, preset="paper", raw=True)
    m = data.generate(c, tmp_path / "paper", workers=1, progress=False)
    assert m["fields"]["front"]["shape"] == [3, 224, 224] and m["fields"]["lidar_counts"]["shape"] == [2, 224, 224]
    assert m["raw_fields"]["rgb_front"]["shape"] == [600, 800, 3]
    item = data.MinitownDataset(tmp_path / "paper", split="val")[1]
    assert tuple(item["front"].shape) == (3, 224, 224) and tuple(item["focus"].shape) == (3, 128, 128)
    assert tuple(item["left"].shape) == (3, 128, 128) and tuple(item["lidar"].shape) == (3, 224, 224)
    assert item["lidar"].max() > 0 and np.isfinite(item["front"].numpy()).all()
    from interfuser_lite.model import PRESETS

    p = PRESETS["paper"]
    assert (p.front_size, p.side_size, p.focus_size, p.lidar_size) == (224, 128, 128, 224)   # what train reads
