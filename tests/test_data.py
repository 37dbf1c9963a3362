"""The data set: shard format, manifest, determinism, resume, the Dataset, corrupt shards.

Most tests drive generation with `synthetic_driver` (random arrays of the right shapes,
seeded by the chunk) so the bookkeeping is tested in milliseconds; `test_real_*` run
the actual expert, sensors and labels on a few frames.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from interfuser_lite import data, labels
from interfuser_lite.data import cli as data_cli
from interfuser_lite.data import generation

torch.set_num_threads(1)


def synthetic_driver(cfg: data.GenerateConfig, chunk: data.Chunk) -> dict[str, np.ndarray]:
    """A stand-in for `drive_chunk`: 2-6 frames of seeded random arrays of the right shapes."""
    rng = np.random.default_rng(chunk.seed)
    n = min(int(rng.integers(2, 7)), cfg.max_chunk_frames)
    out = {}
    for k, (shape, dtype) in data.frame_fields(cfg.preset).items():
        if np.dtype(dtype) == np.uint8:
            out[k] = rng.integers(0, 256, (n, *shape), dtype=np.uint8)
        else:
            out[k] = rng.normal(size=(n, *shape)).astype(dtype)
    out["lidar_counts"] = rng.integers(0, 8, out["lidar_counts"].shape, dtype=np.uint8)
    out["density_map"][..., 0] = rng.uniform(0, 1, out["density_map"].shape[:-1])
    actors = np.zeros(3 * n, data.ACTOR_DTYPE)
    actors["frame"] = np.repeat(np.arange(n), 3)
    actors["x"] = rng.normal(size=3 * n)
    out["actors"] = actors
    if cfg.raw:
        raw_frame = np.arange(0, n, cfg.raw_every, dtype=np.int32)
        out["raw_frame"] = raw_frame
        for k, (shape, dtype) in data.raw_fields(cfg.preset).items():
            out[k] = rng.integers(0, 256, (len(raw_frame), *shape), dtype=np.uint8)
        sizes = rng.integers(5, 20, len(raw_frame))
        out["lidar_points"] = rng.normal(size=(int(sizes.sum()), 4)).astype(cfg.raw_points_dtype)
        out["lidar_offsets"] = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    out.update(town=np.array(chunk.town), route=np.array(chunk.route), weather=np.array(chunk.weather),
               chunk=np.array(chunk.index, dtype=np.int64), seed=np.array(chunk.seed, dtype=np.int64))
    return out


def cfg(frames=15, **kw) -> data.GenerateConfig:
    return data.GenerateConfig(towns=["town01", "town02"], weathers=["clear_noon", "rain"], frames=frames, **kw)


def shas(manifest):
    return [(s["file"], s["sha256"], s["frames"]) for s in manifest["shards"]]


# ----------------------------------------------------------------------------- format
def test_write_shard_is_deterministic_and_round_trips(tmp_path):
    arrays = {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "town": np.array("town01"),
              "actors": np.zeros(2, data.ACTOR_DTYPE)}
    h1 = data.write_shard(tmp_path / "x.npz", arrays)
    import time
    time.sleep(1.1)   # np.savez would stamp a new time here
    h2 = data.write_shard(tmp_path / "y.npz", arrays)
    assert h1 == h2 == data.sha256_file(tmp_path / "x.npz")
    back = data.read_shard(tmp_path / "x.npz")
    np.testing.assert_array_equal(back["a"], arrays["a"])
    assert back["town"].item() == "town01" and back["actors"].dtype == data.ACTOR_DTYPE
    assert not list(tmp_path.glob("*.tmp"))


def test_chunk_plan_cycles_routes_and_weathers():
    c = cfg()
    routes = data.route_list(c)
    assert routes[0][0] == "town01" and routes[1][0] == "town02"          # towns interleaved
    assert {r.split("-")[0] for _, r in routes[:4]} == {"short", "long"}  # kinds interleaved
    P = len(routes)
    plans = [data.chunk_plan(c, k, routes) for k in range(2 * P)]
    assert plans[0].weather != plans[P].weather                           # next pass, next weather
    assert plans[0].route == plans[P].route and plans[0].seed != plans[P].seed
    assert data.chunk_seed(0, 5) == data.chunk_seed(0, 5) != data.chunk_seed(1, 5)


def test_generate_manifest_and_exact_frame_count(tmp_path):
    m = data.generate(cfg(), tmp_path / "ds", driver=synthetic_driver, progress=False)
    assert m["total_frames"] == 15 and sum(s["frames"] for s in m["shards"]) == 15
    assert m["complete"] and m["config"]["frames"] == 15
    on_disk = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(m))
    for s in m["shards"]:
        assert data.sha256_file(tmp_path / "ds" / s["file"]) == s["sha256"]
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == sorted(
        ["manifest.json"] + [s["file"] for s in m["shards"]])   # no leftovers


def test_generate_same_bytes_for_any_worker_count(tmp_path):
    m1 = data.generate(cfg(), tmp_path / "w1", workers=1, driver=synthetic_driver, progress=False)
    m2 = data.generate(cfg(), tmp_path / "w2", workers=2, driver=synthetic_driver, progress=False)
    assert shas(m1) == shas(m2)
    m3 = data.generate(cfg(seed=1), tmp_path / "s1", driver=synthetic_driver, progress=False)
    assert shas(m3) != shas(m1)


def test_resume_after_kill_gives_identical_manifest(tmp_path):
    ref = data.generate(cfg(), tmp_path / "ref", driver=synthetic_driver, progress=False)
    out = tmp_path / "ds"
    shutil.copytree(tmp_path / "ref", out)
    # Simulate a kill: one shard lost, another corrupted, a half-written tmp left behind.
    (out / ref["shards"][1]["file"]).unlink()
    with open(out / ref["shards"][0]["file"], "r+b") as f:
        f.seek(100)
        f.write(b"garbage")
    (out / "shard-00003.npz.part").write_bytes(b"half a shard")
    with pytest.raises(ValueError, match="--resume"):
        data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    stats = {}
    m = data.generate(cfg(), out, resume=True, driver=synthetic_driver, progress=False, stats=stats)
    assert shas(m) == shas(ref)
    assert stats["frames_generated"] == ref["shards"][0]["frames"] + ref["shards"][1]["frames"]   # the two repaired
    assert not list(out.glob("*.part")) and not list(out.glob("*.tmp"))
    with pytest.raises(ValueError, match="another config"):
        data.generate(cfg(frames=30), out, resume=True, driver=synthetic_driver, progress=False)


@pytest.mark.parametrize("damage", ["truncated", "empty", "not_json", "other_format"])
def test_a_damaged_manifest_is_rebuilt_from_the_shards_that_verify(tmp_path, damage, capsys):
    ref = data.generate(cfg(), tmp_path / "ref", driver=synthetic_driver, progress=False)
    out = tmp_path / "ds"
    shutil.copytree(tmp_path / "ref", out)
    manifest = out / data.MANIFEST
    text = manifest.read_text()
    manifest.write_text({"truncated": text[: len(text) // 2], "empty": "", "not_json": "garbage{",
                         "other_format": json.dumps({"format": "other", "version": 0})}[damage])
    with pytest.raises(ValueError, match="--resume"):   # the message names the command that works
        data.MinitownDataset(out)
    (out / ref["shards"][2]["file"]).write_bytes(b"broken shard")        # one shard broken as well
    good_mtime = (out / ref["shards"][0]["file"]).stat().st_mtime_ns
    calls = []

    def counting_driver(c, chunk):
        calls.append(chunk.index)
        return synthetic_driver(c, chunk)

    m = data.generate(cfg(), out, resume=True, driver=counting_driver, progress=False)
    assert shas(m) == shas(ref)                                          # byte for byte the clean run
    assert calls == [ref["shards"][2]["chunk"]]                          # only the broken shard again
    assert (out / ref["shards"][0]["file"]).stat().st_mtime_ns == good_mtime   # intact shards kept as they are
    assert (out / (data.MANIFEST + ".damaged")).exists() and "rebuilt from" in capsys.readouterr().out


def test_bad_generation_options(tmp_path):
    with pytest.raises(ValueError, match="unknown town"):
        data.parse_towns("town01,townXX")
    with pytest.raises(ValueError, match="unknown weather"):
        data.parse_weathers("sunny")
    assert data.parse_weathers("test") == ["dusk", "night"]
    with pytest.raises(ValueError, match="frames"):
        data.generate(cfg(frames=0), tmp_path / "x", driver=synthetic_driver, progress=False)


# ----------------------------------------------------------------------------- Dataset
@pytest.fixture(scope="module")
def synthetic_set(tmp_path_factory):
    root = tmp_path_factory.mktemp("set") / "ds"
    data.generate(cfg(frames=12, raw=True), root, driver=synthetic_driver, progress=False)
    return root


def test_dataset_items_shapes_and_dtypes(synthetic_set):
    ds = data.MinitownDataset(synthetic_set, split="val")
    assert len(ds) == 12
    item = ds[5]
    expect = {"front": (3, 112, 112), "left": (3, 64, 64), "right": (3, 64, 64), "focus": (3, 64, 64),
              "lidar": (3, 112, 112), "goal": (2,), "goal_next": (2,), "speed": (), "waypoints": (10, 2),
              "density": (20, 20, 7), "traffic": (3,)}
    assert {k: tuple(v.shape) for k, v in item.items()} == expect
    assert all(v.dtype == torch.float32 for v in item.values())
    # Values: normalised images, BEV from counts, density normalised.
    s, j = ds.locate(5)
    raw = data.read_shard(synthetic_set / ds.shards[s]["file"])
    from interfuser_lite.preprocess import normalize_image
    np.testing.assert_allclose(item["front"].numpy(), normalize_image(raw["front"][j]), atol=1e-5)
    np.testing.assert_allclose(item["density"].numpy(), labels.normalize_density(raw["density_map"][j]), atol=1e-6)
    counts = raw["lidar_counts"][j].astype(np.float32)
    np.testing.assert_allclose(item["lidar"][2].numpy(), np.minimum(counts, 5).sum(0) / 5, atol=1e-6)
    # Evaluation items are the same every time.
    torch.testing.assert_close(ds[5]["front"], item["front"])


def test_dataset_augmentation_seeded_and_bounded(synthetic_set):
    ds = data.MinitownDataset(synthetic_set, split="train", seed=3)
    ev = data.MinitownDataset(synthetic_set, split="val")
    a, b = ds[4], ds[4]
    torch.testing.assert_close(a["front"], b["front"])            # seeded per item
    assert not torch.allclose(a["front"], ev[4]["front"])         # but augmented
    torch.testing.assert_close(a["waypoints"], ev[4]["waypoints"])  # labels untouched
    torch.testing.assert_close(a["lidar"], ev[4]["lidar"])
    ds.set_epoch(1)
    assert not torch.allclose(ds[4]["front"], a["front"])         # another epoch, another draw


def test_night_augmentation_darkens_every_view_by_one_factor(synthetic_set):
    day = data.MinitownDataset(synthetic_set, split="train", seed=3)
    night = data.MinitownDataset(synthetic_set, split="train", seed=3, night=1.0)
    a, b = day[4], night[4]
    mean, std = torch.tensor([0.485, 0.456, 0.406])[:, None, None], torch.tensor([0.229, 0.224, 0.225])[:, None, None]
    ratios = []
    for v in ("front", "left", "right", "focus"):
        raw_day, raw_night = a[v] * std + mean, b[v] * std + mean        # back to [0, 1] pixels
        lit = raw_day > 0.05
        ratios.append((raw_night[lit] / raw_day[lit]).median())
    assert data.NIGHT_FACTOR[0] - 1e-3 <= ratios[0] <= data.NIGHT_FACTOR[1] + 1e-3
    torch.testing.assert_close(torch.stack(ratios), ratios[0].expand(4), atol=1e-2, rtol=0)   # one factor a frame
    torch.testing.assert_close(a["lidar"], b["lidar"])                                         # the LiDAR sees no night
    plain = data.MinitownDataset(synthetic_set, split="train", seed=3, night=0.0)
    torch.testing.assert_close(plain[4]["front"], a["front"], atol=0, rtol=0)   # off: the same draws as before
    with pytest.raises(ValueError, match="night"):
        data.MinitownDataset(synthetic_set, night=1.5)


def test_night_view_keeps_lit_lamps_lit():
    from interfuser_lite.sensors.materials import LAMP_DARK_RGB, LAMP_LIT_RGB, SIGN_RED_RGB

    img = torch.full((3, 8, 8), 120.0)
    for k, (state, rgb) in enumerate(LAMP_LIT_RGB.items()):
        img[:, k, :2] = torch.tensor(rgb, dtype=torch.float32)[:, None] - 20      # a lit lamp, slightly off
        img[:, k, 2:4] = torch.tensor(LAMP_DARK_RGB[state], dtype=torch.float32)[:, None]
    img[:, 5, :] = torch.tensor(SIGN_RED_RGB, dtype=torch.float32)[:, None]     # a stop sign's red
    mask = data.lamp_mask(img)
    assert mask[:3, :2].all() and mask.sum() == 6                               # lit lamps only
    out = data.night_view(img, 0.25)
    torch.testing.assert_close(out[:, :3, :2], img[:, :3, :2])                   # lamps glow on
    torch.testing.assert_close(out[:, 5], img[:, 5] * 0.25)                      # the sign darkens
    torch.testing.assert_close(out[:, 6:], img[:, 6:] * 0.25)


def test_augment_image_identity_at_unit_factors():
    img = torch.rand(3, 16, 16, generator=torch.Generator().manual_seed(0)) * 255

    class Fixed:
        def uniform(self, lo, hi):
            return 1.0
    torch.testing.assert_close(data.augment_image(img, Fixed()), img, atol=1e-3, rtol=0)  # float32 round-off


def test_augment_image_is_the_three_jitters_in_turn():
    # The definition, written out with torch: bilinear rescale (align_corners=False), then
    # brightness, contrast about the mean grey, saturation about each pixel's grey, then the clamp.
    import numpy as np
    import torch.nn.functional as F

    luma = torch.tensor([0.299, 0.587, 0.114])[:, None, None]
    for k, size in enumerate((64, 112, 64, 112, 64, 112)):
        img = torch.rand(3, size, size, generator=torch.Generator().manual_seed(k)) * 255
        rng = np.random.default_rng(k)
        s = rng.uniform(*data.SCALE_RANGE)
        n = round(size * s)
        x = F.interpolate(img[None], size=(n, n), mode="bilinear", align_corners=False)[0]
        if n >= size:
            a = (n - size) // 2
            x = x[:, a:a + size, a:a + size]
        else:
            a = (size - n) // 2
            x = F.pad(x, (a, size - n - a, a, size - n - a))
        b, c, sat = (rng.uniform(1 - j, 1 + j) for j in (data.BRIGHTNESS, data.CONTRAST, data.SATURATION))
        x = x * b
        x = (x - (x * luma).sum(0).mean()) * c + (x * luma).sum(0).mean()
        grey = (x * luma).sum(0, keepdim=True)
        want = (grey + (x - grey) * sat).clamp(0, 255)
        got = data.augment_image(img, np.random.default_rng(k))
        assert got.shape == img.shape and got.dtype == torch.float32
        torch.testing.assert_close(got, want, atol=0.02, rtol=0)  # grey levels of 255: resize round-off


def test_dataset_dataloader_and_sampler(synthetic_set):
    ds = data.MinitownDataset(synthetic_set, split="val", max_open_shards=1)
    sampler = data.ShardShuffleSampler(ds, seed=0)
    order = list(sampler)
    assert sorted(order) == list(range(len(ds)))
    shard_of = [ds.locate(i)[0] for i in order]
    changes = sum(a != b for a, b in zip(shard_of, shard_of[1:]))
    assert changes == len(ds.shards) - 1                          # one visit per shard
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, sampler=sampler)))
    assert batch["front"].shape == (4, 3, 112, 112) and batch["speed"].shape == (4,)


def test_load_frame_has_raw_sensors(synthetic_set):
    f = data.load_frame(synthetic_set, 3)
    assert f["rgb_front"].shape == (300, 400, 3) and f["lidar_points"].shape[1] == 4
    assert (f["actors"]["frame"] == data.MinitownDataset(synthetic_set).locate(3)[1]).all()
    assert isinstance(f["town"], str)


def test_missing_manifest_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no manifest.json.*generate"):
        data.MinitownDataset(tmp_path)


def test_corrupt_truncated_and_mismatched_shards_named(synthetic_set, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(synthetic_set, root)
    m = json.loads((root / "manifest.json").read_text())
    bad = root / m["shards"][1]["file"]
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])   # truncated
    ds = data.MinitownDataset(root, split="val")
    ds[0]                                                          # shard 0 is fine
    first_of_bad = int(ds.offsets[1])
    with pytest.raises(ValueError, match=rf"{bad.name}.*corrupt or truncated.*--resume"):
        ds[first_of_bad]
    bad.unlink()
    with pytest.raises(FileNotFoundError, match=rf"{bad.name}.*missing"):
        data.MinitownDataset(root, split="val")[first_of_bad]
    # A shard whose arrays disagree with the manifest (sha recomputed so only shapes differ).
    good = data.read_shard(root / m["shards"][0]["file"])
    good["front"] = good["front"][:, :, :, :100]
    m["shards"][0]["sha256"] = data.write_shard(root / m["shards"][0]["file"], good)
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match=r"front is uint8\[.*100\], the manifest says uint8\[.*112\]"):
        data.MinitownDataset(root, split="val")[0]


def test_cli_registers_commands():
    from interfuser_lite.__main__ import build_parser

    args = build_parser().parse_args(["generate", "--towns", "town05", "--weathers", "test", "--frames", "7",
                                      "--out", "x", "--workers", "1", "--resume", "--raw"])
    assert args.func is data_cli._cmd_generate and args.frames == 7 and args.resume and args.raw
    args = build_parser().parse_args(["sample", "--out", "y"])
    assert args.func is data_cli._cmd_sample


def test_contact_sheet_png(synthetic_set, tmp_path):
    f = data.load_frame(synthetic_set, 2)
    f["density_map"] = np.zeros_like(f["density_map"])
    f["density_map"][5, 7] = [1.0, 0.0, 0.0, 0.3, 2.3, 0.9, 4.0]
    objs = data.density_objects(f["density_map"])
    assert len(objs) == 1 and objs[0]["x"] == pytest.approx(12.5) and objs[0]["y"] == pytest.approx(2.5)
    out = tmp_path / "sheet.png"
    data.contact_sheet(f, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


# ----------------------------------------------------------------------------- the real pipeline
def _real_cfg(**kw) -> data.GenerateConfig:
    # Two towns, two frames per route run: seconds, yet every stage (world, expert, sensors,
    # crops, BEV, labels, shards) is the real one.
    return data.GenerateConfig(towns=["town01", "town03"], weathers=["clear_noon", "night"], frames=5,
                               max_chunk_frames=2, seed=7, **kw)


def _needs_rig():
    import interfuser_lite.sensors as sensors
    if not hasattr(sensors, "SensorRig"):
        pytest.skip("interfuser_lite.sensors.SensorRig not written yet")


def test_real_generation_round_trip(tmp_path):
    _needs_rig()
    m = data.generate(_real_cfg(raw=True), tmp_path / "real", workers=1, progress=False)
    assert m["total_frames"] == 5 and [s["frames"] for s in m["shards"]] == [2, 2, 1]
    assert [s["town"] for s in m["shards"]] == ["town01", "town03", "town01"]
    ds = data.MinitownDataset(tmp_path / "real", split="train")
    assert len(ds) == 5
    for i in range(len(ds)):
        item = ds[i]
        assert item["front"].shape == (3, 112, 112) and item["lidar"].shape == (3, 112, 112)
        assert torch.isfinite(item["front"]).all() and item["lidar"].max() > 0   # the LiDAR sees the ground
        assert item["speed"] >= 0 and item["waypoints"][-1, 0] > 5.0             # route runs ahead
    f = data.load_frame(tmp_path / "real", 1)
    assert f["rgb_front"].shape == (300, 400, 3) and f["rgb_front"].std() > 5    # a real picture
    assert len(f["lidar_points"]) > 1000 and len(f["actors"]) > 0
    # The stored crops are the preprocessing of the stored raw images.
    from interfuser_lite.preprocess import crop_views
    views = crop_views(f)
    for v in ("front", "left", "right", "focus"):
        np.testing.assert_array_equal(views[v], f[v])


def test_real_generation_deterministic_across_workers(tmp_path):
    _needs_rig()
    m1 = data.generate(_real_cfg(), tmp_path / "a", workers=1, progress=False)
    m2 = data.generate(_real_cfg(), tmp_path / "b", workers=2, progress=False)
    assert shas(m1) == shas(m2)


def test_real_cli_generate(tmp_path, capsys):
    _needs_rig()
    from interfuser_lite.__main__ import main

    out = tmp_path / "cli"
    assert main(["generate", "--towns", "town02", "--weathers", "wet", "--frames", "2", "--out", str(out),
                 "--workers", "1"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["frames"] == 2
    assert main(["generate", "--towns", "town02", "--weathers", "wet", "--frames", "2", "--out", str(out),
                 "--workers", "1"]) == 2                                  # exists: needs --resume
    assert main(["generate", "--towns", "townXX", "--out", str(out)]) == 2   # clear one-line error


def test_raw_every_keeps_raw_sensors_of_some_frames_and_truncates(tmp_path):
    m = data.generate(cfg(frames=13, raw=True, raw_every=3), tmp_path / "r", driver=synthetic_driver, progress=False)
    assert m["raw_fields"]["rgb_front"]["shape"] == [300, 400, 3]
    ds = data.MinitownDataset(tmp_path / "r")
    for i in range(len(ds)):
        s, j = ds.locate(i)
        f = data.load_frame(tmp_path / "r", i)
        assert ("rgb_front" in f) == (j % 3 == 0)
        if j % 3 == 0:
            assert f["lidar_points"].dtype == np.float32 and f["lidar_points"].shape[1] == 4
    assert data.raw_indices(tmp_path / "r") == [i for i in range(len(ds)) if ds.locate(i)[1] % 3 == 0]
    last = data.read_shard(tmp_path / "r" / m["shards"][-1]["file"])   # cut to the exact total
    n = m["shards"][-1]["frames"]
    assert len(last["t_s"]) == n and (last["raw_frame"] < n).all()
    assert len(last["rgb_front"]) == len(last["raw_frame"]) == len(last["lidar_offsets"]) - 1
    assert len(last["lidar_points"]) == last["lidar_offsets"][-1]


def test_open_shard_memory_maps_stored_members(tmp_path):
    arrays = {"a": np.arange(24, dtype=np.float32).reshape(2, 3, 4), "b": np.arange(5, dtype=np.uint8),
              "actors": np.zeros(3, data.ACTOR_DTYPE)}
    data.write_shard(tmp_path / "stored.npz", arrays, compress_level=0)
    data.write_shard(tmp_path / "deflated.npz", arrays, compress_level=6)
    assert (tmp_path / "stored.npz").stat().st_size > (tmp_path / "deflated.npz").stat().st_size
    for name in ("stored.npz", "deflated.npz"):
        got = data.open_shard(tmp_path / name, ("a", "b", "actors"))
        for k in arrays:
            np.testing.assert_array_equal(got[k], arrays[k])
            assert got[k].dtype == arrays[k].dtype
    assert not data.open_shard(tmp_path / "stored.npz", ("a",))["a"].flags.owndata   # a view, not a copy
    with pytest.raises(KeyError, match="zz"):
        data.open_shard(tmp_path / "stored.npz", ("zz",))


def test_summarize(synthetic_set):
    st = data.summarize(synthetic_set)
    assert st["frames"] == 12 and sum(st["frames_per_town"].values()) == 12
    assert set(st["traffic_positive_rate"]) == set(labels.TRAFFIC_NAMES)
    assert st["frames_with_objects"] == 1.0


def test_second_generate_on_the_same_folder_is_refused(tmp_path):
    from interfuser_lite import atomic

    out = tmp_path / "ds"
    out.mkdir()
    with atomic.folder_lock(out, "train --out ds"):   # the one lock every writer of a folder takes
        with pytest.raises(atomic.FolderBusy, match=r"`train --out ds` \(pid \d+\) is writing"):
            data.generate(cfg(), out, driver=synthetic_driver, progress=False)
        with pytest.raises(atomic.FolderBusy, match="is writing"):
            data.make_sample(out, driver=synthetic_driver, progress=False)
    assert sorted(p.name for p in out.iterdir()) == []                  # nothing written while refused
    data.generate(cfg(), out, driver=synthetic_driver, progress=False)   # free again
    assert not (out / atomic.LOCK_FILE).exists()


def test_resume_refuses_shards_of_other_code(tmp_path, monkeypatch):
    out = tmp_path / "ds"
    m = data.generate(cfg(), out, driver=synthetic_driver, progress=False)
    assert m["config"]["code"] == data.code_fingerprint() != ""
    monkeypatch.setattr(generation, "code_fingerprint", lambda: "0123456789abcdef")
    with pytest.raises(ValueError, match="another version of the code"):
        data.generate(cfg(), out, resume=True, driver=synthetic_driver, progress=False)


# ----------------------------------------------------------------------------- the committed sample
SAMPLE = Path(__file__).resolve().parents[1] / "datasets" / "sample"
REGENERATE = "python -m interfuser_lite sample --out datasets/sample"


def test_committed_sample_was_made_by_this_code():
    # The lessons and the data card read the committed sample; if world/, sensors/ or labels
    # changed since it was made, a learner regenerating it would get other frames.
    manifest = data.load_manifest(SAMPLE)
    want = asdict(replace(data.sample_config(), code=data.code_fingerprint()))
    assert manifest["config"] == want, f"datasets/sample is stale (made by other code or options): {REGENERATE}"
    assert manifest["complete"] and manifest["total_frames"] == data.SAMPLE_FRAMES
    for entry in manifest["shards"]:
        data.check_shard(SAMPLE, entry, manifest)


def test_the_course_data_and_model_share_one_goal_rule():
    """The sample, `make data` (generate's default), the lite preset and the shipped checkpoint feed the
    goal the same way (labels.select_goal), so the lessons' model runs on the sample mean what they say."""
    from interfuser_lite.model import PRESETS, load_checkpoint

    rule = data.load_manifest(SAMPLE)["config"]["goal_lookahead_m"]
    assert data.GenerateConfig(towns=["town01"], weathers=["clear_noon"], frames=1).goal_lookahead_m == rule
    assert PRESETS["lite"].goal_lookahead_m == load_checkpoint().cfg.goal_lookahead_m == rule


def test_committed_sample_first_shard_regenerates(tmp_path):
    _needs_rig()
    # Same seed, same frames: the first route run of the sample config, made afresh. Byte for byte
    # on the CPU type that made it; on another, per-CPU library code (numpy's vectorised float64
    # functions, AVX2 or AVX-512) may round a last bit otherwise - one pose 1e-14 m apart on an
    # AMD EPYC - so the images, point counts and labels must be the same and every float equal
    # to round-off.
    # The shard's `config` member records the whole set's frame count (100, here 25): compared apart.
    first = data.load_manifest(SAMPLE)["shards"][0]
    m = data.generate(replace(data.sample_config(), frames=first["frames"]), tmp_path / "s", workers=1, progress=False)
    with np.load(SAMPLE / first["file"]) as want, np.load(tmp_path / "s" / m["shards"][0]["file"]) as got:
        assert sorted(want.files) == sorted(got.files), f"datasets/sample does not regenerate: {REGENERATE}"
        assert json.loads(str(want["config"])) == {**json.loads(str(got["config"])), "frames": data.SAMPLE_FRAMES}
        for key in set(want.files) - {"config"}:
            a, b = want[key], got[key]
            assert a.shape == b.shape and a.dtype == b.dtype, f"{key}: {a.shape} {a.dtype} != {b.shape} {b.dtype}"
            if a.dtype.kind == "f":
                np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9, err_msg=f"{key}: {REGENERATE}")
            else:
                assert np.array_equal(a, b), f"{key} differs from datasets/sample: {REGENERATE}"

