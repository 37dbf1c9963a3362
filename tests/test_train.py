"""The trainer: optimiser groups, schedule, overfitting, metrics, checkpoints, resume, torchrun."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from interfuser_lite.labels import cell_centres
from interfuser_lite.model import CHECKPOINT_FORMAT, PRESETS, PRETRAINED_PATH, InterFuserLite, load_checkpoint
from interfuser_lite.training import cli, fine_tune, recipe, sampling
from interfuser_lite.training import trainer as T
from interfuser_lite.training.config import TrainConfig
from interfuser_lite.training.validation import (
    match_count,
    matched_truth,
    target_objects,
    target_objects_and_kinds,
    validation_metrics,
)

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]

# Narrow but with the real token grids; a step of batch 8 takes a few milliseconds.
TINY_OVERRIDES = dict(d_model=32, n_heads=2, ffn_dim=64, density_hidden=32, lite_widths=(8, 16, 24),
                      lite_stem=8, n_encoder_layers=1, n_decoder_layers=1)
TINY = PRESETS["lite"].replace(**TINY_OVERRIDES)

SYNTHETIC_SOURCE = '''
import numpy as np
import torch
from interfuser_lite.labels import cell_centres, normalize_density


class SyntheticDataset(torch.utils.data.Dataset):
    """Frames with the data set's keys and shapes; targets are a function of the inputs.

    Labels are learnable from the inputs: one object drawn as a bright box in the LiDAR
    BEV, the traffic bits added to the front image's channels, the path bending towards
    the goal.
    """

    def __init__(self, n, seed=0):
        self.n, self.seed = n, seed

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        g = torch.Generator().manual_seed(self.seed * 10_000 + i)
        r = np.random.default_rng(self.seed * 10_000 + i)
        traffic = (r.random(3) < [0.5, 0.2, 0.3]).astype(np.float32)
        item = {"front": torch.randn(3, 112, 112, generator=g) * 0.5 + torch.tensor(traffic)[:, None, None]}
        for v in ("left", "right", "focus"):
            item[v] = torch.randn(3, 64, 64, generator=g)
        # one object; the LiDAR BEV (0.25 m cells, row 0 = 28 m ahead, column 0 = 14 m left) shows it
        ci, cj = int(r.integers(2, 15)), int(r.integers(2, 18))
        centre = cell_centres()[ci, cj] + r.uniform(-0.4, 0.4, 2)  # ego frame (x fwd, y left) [m]
        lidar = torch.rand(3, 112, 112, generator=g) * 0.1
        row, col = int((28 - centre[0]) / 0.25), int((14 - centre[1]) / 0.25)
        lidar[:, max(0, row - 8) : row + 8, max(0, col - 4) : col + 4] = 1.0
        item["lidar"] = lidar
        dens = np.zeros((20, 20, 7), np.float32)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                cc = cell_centres()[ci + di, cj + dj]
                d = np.hypot(*(centre - cc))
                dens[ci + di, cj + dj] = [np.sqrt(0.5 / max(0.5, d)), *(centre - cc), 0.3, 2.2, 0.9, 4.0]
        item["density"] = torch.from_numpy(normalize_density(dens))
        item["goal"] = torch.tensor([30.0, r.uniform(-10, 10)], dtype=torch.float32)
        item["goal_next"] = item["goal"] * 2
        s = 2.0 * np.arange(1, 11)  # a path curving towards the goal
        item["waypoints"] = torch.tensor(np.stack([s, item["goal"][1].item() / 900 * s**2], -1), dtype=torch.float32)
        item["traffic"] = torch.from_numpy(traffic)
        item["speed"] = torch.tensor(float(r.uniform(0, 6)))
        return item
'''
exec(SYNTHETIC_SOURCE)  # the same class the torchrun subprocess test imports from a file


def tiny_config(tmp_path: Path, **kw) -> TrainConfig:
    base = dict(out=str(tmp_path / "run"), epochs=1, batch_size=4, workers=0, log_every=2, lr=2e-3,
                model_overrides=dict(TINY_OVERRIDES), device="cpu")
    base.update(kw)
    return TrainConfig(**base)


def test_parameter_groups_give_backbones_0_4x_the_lr():
    model = InterFuserLite(TINY)
    groups = recipe.parameter_groups(model, lr=1e-3, backbone_lr_ratio=0.4, weight_decay=0.05)
    by_name = {g["name"]: g for g in groups}
    assert by_name["backbone"]["lr"] == pytest.approx(4e-4)
    assert by_name["transformer"]["lr"] == pytest.approx(1e-3)
    assert by_name["transformer"]["weight_decay"] == 0.05 and by_name["transformer_no_decay"]["weight_decay"] == 0
    n = sum(p.numel() for g in groups for p in g["params"])
    assert n == sum(p.numel() for p in model.parameters())  # every parameter exactly once
    backbone_ids = {id(p) for g in groups if g["name"].startswith("backbone") for p in g["params"]}
    assert backbone_ids == {id(p) for m in (model.camera_backbone, model.lidar_backbone) for p in m.parameters()}


def test_lr_schedule_warms_up_linearly_then_decays_by_cosine():
    total, warm = 100, 10
    f = [recipe.lr_factor(s, total, warm) for s in range(total)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a < b for a, b in zip(f[:10], f[1:10]))
    assert all(a >= b for a, b in zip(f[10:], f[11:]))
    assert f[-1] < 0.02 and recipe.lr_factor(total, total, warm) == pytest.approx(recipe.MIN_LR_FRACTION)


def test_batch_of_8_overfits_to_near_zero_loss():
    torch.manual_seed(0)
    data = SyntheticDataset(8)
    batch = torch.utils.data.default_collate([data[i] for i in range(8)])
    model = InterFuserLite(TINY)
    optimizer = torch.optim.AdamW(recipe.parameter_groups(model, 1e-2, 0.4, 0.0))
    steps = 250  # ~20 s of CPU: per-step overhead, not image size, dominates at this width
    for step in range(steps):
        for g in optimizer.param_groups:  # the trainer's schedule: warm-up, cosine
            g["lr"] = g["base_lr"] * recipe.lr_factor(step, steps, 10)
        parts = recipe.train_step(model, batch, optimizer, grad_clip=10.0)
        if step == 0:
            first = parts
    print(f"overfit: loss {first['total']:.3f} -> {parts['total']:.4f}", parts)
    assert parts["total"] < 0.08 * first["total"] and parts["total"] < 0.2
    assert parts["pt"] < 0.05  # [m] mean |error| per coordinate
    assert parts["tf"] < 0.01
    assert parts["meta"] < 0.1 * first["meta"]
    assert parts["prob"] < 0.75 * first["prob"]  # the density map starts to localise the objects


def test_target_objects_and_matching():
    dens = np.zeros((20, 20, 7), np.float32)
    centre = np.array([5.2, -1.3])  # ego frame: 5.2 m ahead, 1.3 m right
    for i, j in [(12, 10), (12, 11), (13, 10)]:
        dens[i, j, 0] = 1.0
        dens[i, j, 1:3] = centre - cell_centres()[i, j]
    dens[0, 0, 0] = 0.7
    dens[0, 0, 1:3] = [0.2, 0.1]
    objs = target_objects(dens)
    assert objs.shape == (2, 2)
    assert np.allclose(sorted(objs.tolist()), sorted([centre.tolist(), (cell_centres()[0, 0] + [0.2, 0.1]).tolist()]))
    pred = np.array([[5.0, -1.0], [5.5, -1.5], [10.0, 9.0]])
    assert match_count(pred, objs) == 1  # two near the same object: one match, one false positive
    assert match_count(pred, objs, radius_m=8.0) == 2  # (10, 9) now reaches (17.7, 9.6)
    assert match_count(np.zeros((0, 2)), objs) == 0
    assert matched_truth(pred, objs).tolist() == [np.allclose(o, centre) for o in objs]   # which one was found
    dens[12:14, 10:12, 4:6] = [2.25, 0.95]     # the first object a car's extents, the second a pedestrian's
    dens[0, 0, 4:6] = [0.25, 0.25]
    xy, kinds = target_objects_and_kinds(dens)
    assert sorted(kinds[np.argsort(xy[:, 0])].tolist()) == [0, 2] and kinds[np.argmin(xy[:, 0])] == 0


def test_evaluate_reports_driving_metrics():
    model = InterFuserLite(TINY)
    loader = torch.utils.data.DataLoader(SyntheticDataset(6), batch_size=3)
    m = validation_metrics(model, loader, torch.device("cpu"), progress=False)
    for key in ("total", "waypoint_l1_m", "waypoint_mae_m", "waypoint_ade_m", "detection_precision",
                "detection_recall", "detection_f1", "light_accuracy", "stop_accuracy", "junction_accuracy"):
        assert key in m and np.isfinite(m[key])
    assert m["objects"] == 6 and m["frames"] == 6
    assert 0 <= m["light_accuracy"] <= 1
    assert m["waypoint_mae_m"] <= m["waypoint_l1_m"] <= 2 * m["waypoint_mae_m"] + 1e-6


class OracleModel(torch.nn.Module):
    """Answers with the targets of SyntheticDataset frames (looked up by the goal), traffic inverted on demand."""

    def __init__(self, data, flip_traffic=False):
        super().__init__()
        self.items = {round(float(data[i]["goal"][1]), 5): data[i] for i in range(len(data))}
        self.flip = flip_traffic

    def forward(self, batch):
        items = [self.items[round(float(g), 5)] for g in batch["goal"][:, 1]]
        traffic = torch.stack([it["traffic"] for it in items])
        traffic = 1 - traffic if self.flip else traffic
        return {"waypoints": torch.stack([it["waypoints"] for it in items]),
                "density": torch.stack([it["density"] for it in items]),
                "traffic": (traffic * 2 - 1) * 10}  # confident logits


def test_evaluate_on_the_ground_truth_scores_perfectly():
    data = SyntheticDataset(10)
    loader = torch.utils.data.DataLoader(data, batch_size=5)
    m = validation_metrics(OracleModel(data), loader, torch.device("cpu"), progress=False)
    assert m["waypoint_l1_m"] == 0 and m["waypoint_ade_m"] == 0
    assert m["light_accuracy"] == m["stop_accuracy"] == m["junction_accuracy"] == 1
    assert m["detection_recall"] == 1 and m["detection_precision"] >= 0.5  # two cells > 0.9 count twice
    assert m["detection_f1_merged"] == 1
    kinds = ("vehicle", "bicycle", "pedestrian")
    assert sum(m[f"objects_{k}"] for k in kinds) == m["objects"]
    assert all(m[f"detection_recall_{k}"] == 1 for k in kinds if m[f"objects_{k}"])
    wrong = validation_metrics(OracleModel(data, flip_traffic=True), loader, torch.device("cpu"), progress=False)
    assert wrong["light_accuracy"] == 0 and wrong["light_balanced_accuracy"] == 0
    rate = np.mean([float(data[i]["traffic"][0]) for i in range(10)])
    assert wrong["light_positive_rate"] == pytest.approx(rate)


def test_train_writes_run_dir_and_checkpoint_round_trip(tmp_path):
    cfg = tiny_config(tmp_path, max_steps=4)
    result = T.train(cfg, train_set=SyntheticDataset(16), val_set=SyntheticDataset(4, seed=1))
    out = Path(result["out"])
    for name in ("last.pt", "best.pt", "model.pt", "metrics.json", "log.txt", "curves.png", "config.json"):
        assert (out / name).exists(), name
    assert not list(out.glob("*.tmp"))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics[0]["step"] == 4 and "detection_f1" in metrics[0]
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # round trip: the loaded model predicts what the saved metrics say
    model = load_checkpoint(out / "model.pt")
    assert not model.training and model.cfg == PRESETS["lite"].replace(**TINY_OVERRIDES)
    loader = torch.utils.data.DataLoader(SyntheticDataset(4, seed=1), batch_size=4)
    again = validation_metrics(model, loader, torch.device("cpu"), progress=False)
    assert again["total"] == pytest.approx(metrics[0]["total"], rel=1e-5)
    ckpt = torch.load(out / "last.pt", weights_only=True)
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, ckpt["model"][k])


def test_same_seed_same_metrics_and_resume_mid_epoch_continues(tmp_path, monkeypatch):
    # 12 frames, batch 4: 3 steps per epoch, 2 epochs; checkpoints every 2 steps and at epoch ends
    kw = dict(epochs=2, val_every=2)
    train_set, val_set = SyntheticDataset(12), SyntheticDataset(4, seed=1)
    straight = T.train(tiny_config(tmp_path / "a", **kw), train_set, val_set)
    T.train(tiny_config(tmp_path / "b", **kw), train_set, val_set)
    ma = json.loads((tmp_path / "a" / "run" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "run" / "metrics.json").read_text())
    assert [m["step"] for m in ma] == [2, 3, 4, 6]
    assert [{**m, "time_s": 0} for m in ma] == [{**m, "time_s": 0} for m in mb]  # same seed, same metrics

    # a crash during step 5 (mid-epoch 2, after the step-4 checkpoint), then --resume
    real_step = T.train_step
    calls = {"n": 0}

    def crashing_step(*args):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt("simulated crash")
        return real_step(*args)

    monkeypatch.setattr(T, "train_step", crashing_step)
    with pytest.raises(KeyboardInterrupt):
        T.train(tiny_config(tmp_path / "c", **kw), train_set, val_set)
    monkeypatch.setattr(T, "train_step", real_step)
    assert torch.load(tmp_path / "c" / "run" / "last.pt", weights_only=True)["step"] == 4
    resumed = T.train(tiny_config(tmp_path / "c", resume=True, **kw), train_set, val_set)
    assert resumed["steps"] == straight["steps"] == 6
    sa = torch.load(tmp_path / "a" / "run" / "last.pt", weights_only=True)["model"]
    sc = torch.load(tmp_path / "c" / "run" / "last.pt", weights_only=True)["model"]
    for k in sa:
        torch.testing.assert_close(sa[k], sc[k], rtol=1e-5, atol=1e-6)
    mc = json.loads((tmp_path / "c" / "run" / "metrics.json").read_text())
    assert [m["step"] for m in mc] == [2, 3, 4, 6]
    assert mc[-1]["total"] == pytest.approx(ma[-1]["total"], rel=1e-5)
    assert "resume at step 4" in (tmp_path / "c" / "run" / "log.txt").read_text()


def test_speed_switches_change_no_result(tmp_path):
    """The prefetching thread: the same weights and metrics as without it."""
    from interfuser_lite.training.sampling import prefetch_helps

    if not prefetch_helps(1):
        pytest.skip("one core: no core is free for the prefetching thread")
    train_set, val_set = SyntheticDataset(12), SyntheticDataset(4, seed=1)
    fast = T.train(tiny_config(tmp_path / "fast", epochs=2, threads=1), train_set, val_set)
    plain = T.train(tiny_config(tmp_path / "plain", epochs=2, threads=1, prefetch=False), train_set, val_set)
    assert "the next batch loading in a thread" in (tmp_path / "fast" / "run" / "log.txt").read_text()
    assert "loading in a thread" not in (tmp_path / "plain" / "run" / "log.txt").read_text()
    assert fast["steps"] == plain["steps"] == 6
    wf = torch.load(tmp_path / "fast" / "run" / "last.pt", weights_only=True)["model"]
    wp = torch.load(tmp_path / "plain" / "run" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wf[k], wp[k]) for k in wp)             # the same batches in the same order
    same = {k: v for k, v in plain["best"].items() if k != "time_s"}
    assert json.dumps({k: fast["best"][k] for k in same}) == json.dumps(same)   # NaN-safe: the same metrics


def test_prefetch_only_where_a_core_is_free():
    import os

    from interfuser_lite.training.sampling import prefetch_helps

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert not prefetch_helps(cores)       # every core steps: a loading thread would stall them
    assert prefetch_helps(cores - 1) == (cores > 1)


def test_prefetched_keeps_order_stops_early_and_raises_errors():
    from interfuser_lite.training.sampling import prefetched

    assert list(prefetched(range(50), depth=2)) == list(range(50))
    before = {t.name for t in __import__("threading").enumerate()}
    for i in prefetched(iter(range(10**9))):   # an endless source: leaving the loop must stop the thread
        if i == 3:
            break
    assert "prefetch" not in {t.name for t in __import__("threading").enumerate()} - before

    def broken():
        yield 1
        raise OSError("shard 7 is corrupt")

    with pytest.raises(OSError, match="shard 7"):
        list(prefetched(broken()))


def test_epoch_sampler_splits_ranks_and_skips():
    full = list(sampling.EpochSampler(20, 3, seed=0))
    assert len(full) == 18 and len(set(full)) == 18  # 6 whole batches of a permutation
    s = sampling.EpochSampler(20, 3, seed=0)
    s.set_epoch(0, skip_batches=2)
    assert list(s) == full[6:]
    s.set_epoch(1)
    assert list(s) != full  # a new order each epoch
    r0 = list(sampling.EpochSampler(20, 3, 0, rank=0, world=2))
    r1 = list(sampling.EpochSampler(20, 3, 0, rank=1, world=2))
    assert len(r0) == len(r1) == 9 and not set(r0) & set(r1)


def test_weighted_epoch_sampler_draws_heavy_frames_more_and_is_seeded():
    w = np.ones(1000)
    w[:100] = 5.0                                  # 10% of the frames, drawn 5x as often: ~36% of draws
    a, b = list(sampling.EpochSampler(1000, 10, 0, weights=w)), list(sampling.EpochSampler(1000, 10, 0, weights=w))
    assert a == b and len(a) == 1000
    share = np.mean(np.asarray(a) < 100)
    assert 0.30 < share < 0.42, share
    s = sampling.EpochSampler(1000, 10, 0, weights=w)
    s.set_epoch(0, skip_batches=3)
    assert list(s) == a[30:]


def test_turn_weights_and_traffic_pos_weight():
    wp = np.zeros((4, 10, 2), np.float32)
    wp[:, :, 0] = np.arange(2, 21, 2)
    wp[1, -1, 1] = 5.0          # turns left
    wp[2, -1, 1] = -4.5         # turns right
    traffic = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 1]], np.float32)   # frame 3 in a junction
    assert sampling.turn_weights(wp, traffic, 4.0).tolist() == [1.0, 4.0, 4.0, 4.0]
    pw = sampling.traffic_pos_weight(traffic)
    assert pw.tolist() == pytest.approx([3.0, 3.0, 3.0])
    assert sampling.traffic_pos_weight(np.zeros((5, 3))).tolist() == pytest.approx([100.0] * 3)   # capped, never inf


def test_recipe_switches_train_and_are_logged(tmp_path):
    result = T.train(tiny_config(tmp_path, max_steps=2, balance_traffic=True, turn_weight=3.0), SyntheticDataset(8))
    assert result["steps"] == 2
    log_text = (tmp_path / "run" / "log.txt").read_text()
    assert "not in the paper" in log_text and "pos_weight" in log_text and "x3" in log_text
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["train"]
    assert saved["balance_traffic"] is True and saved["turn_weight"] == 3.0
    assert "goal after the target" not in log_text
    two = dict(TINY_OVERRIDES, goal_points=2)
    T.train(tiny_config(tmp_path / "two", max_steps=1, model_overrides=two), SyntheticDataset(8))
    assert "the waypoint GRU also reads the goal after the target" in (tmp_path / "two" / "run" / "log.txt").read_text()


def test_map_loss_switches_reach_the_loss_of_every_step(tmp_path, monkeypatch):
    seen = []
    real = recipe.total_loss
    monkeypatch.setattr(recipe, "total_loss", lambda *a: seen.append(a[3:5]) or real(*a))
    T.train(tiny_config(tmp_path, max_steps=2, map_object_power=0.5, map_negative_weight=10.0), SyntheticDataset(8))
    assert seen == [(0.5, 10.0), (0.5, 10.0)]
    log = (tmp_path / "run" / "log.txt").read_text()
    assert "(object cells)^-0.5" in log and "empty cells x10" in log


def test_init_from_starts_from_a_checkpoints_weights(tmp_path):
    first = T.train(tiny_config(tmp_path / "a", max_steps=2), SyntheticDataset(8))
    ckpt = Path(first["out"]) / "model.pt"
    seen = {}
    real_step = T.train_step

    def spy(model, *args, **kwargs):
        seen.setdefault("weights", {k: v.detach().clone() for k, v in model.state_dict().items()})
        return real_step(model, *args, **kwargs)

    T.train_step = spy
    try:
        T.train(tiny_config(tmp_path / "b", max_steps=1, init_from=str(ckpt), seed=5), SyntheticDataset(8))
    finally:
        T.train_step = real_step
    start = load_checkpoint(ckpt).state_dict()
    assert all(torch.equal(seen["weights"][k], v) for k, v in start.items())
    # a new goal rule changes what the goal input means, not a weight: fine-tuning may change it
    regoaled = dict(TINY_OVERRIDES, goal_lookahead_m=TINY.goal_lookahead_m + 10.0)
    T.train(tiny_config(tmp_path / "d", max_steps=1, init_from=str(ckpt), model_overrides=regoaled),
            SyntheticDataset(8))
    assert load_checkpoint(tmp_path / "d" / "run" / "model.pt").cfg.goal_lookahead_m == TINY.goal_lookahead_m + 10
    other = dict(TINY_OVERRIDES, d_model=TINY_OVERRIDES.get("d_model", 32) * 2)
    with pytest.raises(ValueError, match="init-from"):
        T.train(tiny_config(tmp_path / "c", max_steps=1, init_from=str(ckpt), model_overrides=other),
                SyntheticDataset(8))


def test_init_from_a_one_goal_checkpoint_adds_the_next_goal_at_zero_weight(tmp_path):
    """goal_points 1 -> 2: the goal embedding gains zero columns, so the run starts from the checkpoint's
    exact waypoints whatever the goal after the target; 2 -> 1 would drop an input and is refused."""
    ckpt = Path(T.train(tiny_config(tmp_path / "a", max_steps=1), SyntheticDataset(8))["out"]) / "model.pt"
    one = load_checkpoint(ckpt)
    two = InterFuserLite(TINY.replace(goal_points=2))
    fine_tune.init_weights(two, tiny_config(tmp_path / "b", init_from=str(ckpt)), torch.device("cpu"))
    two.eval()
    batch = torch.utils.data.default_collate([SyntheticDataset(4)[i] for i in range(4)])
    batch["goal_next"] = torch.randn(4, 2) * 40
    with torch.no_grad():
        torch.testing.assert_close(two(batch)["waypoints"], one(batch)["waypoints"])
    assert two.waypoint_head.goal_embedding.weight.shape == (TINY.gru_hidden, 4)
    ckpt_two = tmp_path / "two.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "config": two.cfg.to_dict(), "model": two.state_dict()}, ckpt_two)
    with pytest.raises(ValueError, match="more goal points: 2"):
        fine_tune.init_weights(InterFuserLite(TINY), tiny_config(tmp_path / "c", init_from=str(ckpt_two)),
                       torch.device("cpu"))


def test_train_only_the_waypoint_head_keeps_every_other_weight_and_statistic(tmp_path):
    """--train-only waypoint_head: the perception and the other heads stay the checkpoint's, byte for byte -
    BatchNorm running statistics included, which train mode would move without a single gradient."""
    ckpt = Path(T.train(tiny_config(tmp_path / "a", max_steps=2), SyntheticDataset(8))["out"]) / "model.pt"
    T.train(tiny_config(tmp_path / "b", max_steps=3, init_from=str(ckpt), train_only="waypoint_head", seed=4),
            SyntheticDataset(8))
    start = load_checkpoint(ckpt).state_dict()
    after = load_checkpoint(tmp_path / "b" / "run" / "model.pt").state_dict()
    kept = [k for k in start if not k.startswith("waypoint_head.")]
    assert any("running_mean" in k for k in kept)
    assert all(torch.equal(start[k], after[k]) for k in kept)
    assert not all(torch.equal(start[k], after[k]) for k in start if k.startswith("waypoint_head."))
    assert "only waypoint_head trained" in (tmp_path / "b" / "run" / "log.txt").read_text()
    saved = json.loads((tmp_path / "b" / "run" / "config.json").read_text())
    head = sum(v.numel() for k, v in start.items() if k.startswith("waypoint_head."))
    assert saved["trained_parameters"] == head < saved["parameters"]
    with pytest.raises(ValueError, match=r"'waypoints'.*waypoint_head"):
        T.train(tiny_config(tmp_path / "c", init_from=str(ckpt), train_only="waypoints"), SyntheticDataset(8))
    with pytest.raises(ValueError, match="--init-from"):
        T.train(tiny_config(tmp_path / "d", train_only="waypoint_head"), SyntheticDataset(8))
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_resume_without_checkpoint_and_bad_inputs_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="last.pt"):
        T.train(tiny_config(tmp_path, resume=True), SyntheticDataset(8))
    with pytest.raises(ValueError, match="preset"):
        T.train(tiny_config(tmp_path, preset="huge"), SyntheticDataset(8))
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        T.train(tiny_config(tmp_path, data=str(tmp_path / "nothing"), out=str(tmp_path / "never")))
    assert not (tmp_path / "never").exists()   # a failed start leaves no empty run folder
    with pytest.raises(ValueError, match="batch"):
        T.train(tiny_config(tmp_path, batch_size=32), SyntheticDataset(8))


def test_load_checkpoint_missing_file_names_path_and_command(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.pt.*interfuser_lite train"):
        load_checkpoint(tmp_path / "nope.pt")
    torch.save({"model": {}}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="config"):
        load_checkpoint(tmp_path / "bad.pt")
    # a config that does not fit the weights
    state = InterFuserLite(TINY).state_dict()
    torch.save({"config": PRESETS["lite"].to_dict(), "model": state}, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="do not match"):
        load_checkpoint(tmp_path / "mismatch.pt")


def test_every_bad_checkpoint_file_is_named_with_its_problem_and_a_fix(tmp_path):
    """Random bytes, an empty file, a truncated checkpoint, a code-running pickle, another format:
    one clear message each, naming the file and the command that makes a good one."""
    import pickle

    good = tmp_path / "good.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "config": TINY.to_dict(), "model": InterFuserLite(TINY).state_dict()},
               good)
    cases = {}
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    cases["random.pt"] = "not a PyTorch checkpoint"
    (tmp_path / "empty.pt").write_bytes(b"")
    cases["empty.pt"] = "is empty"
    (tmp_path / "truncated.pt").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    cases["truncated.pt"] = "truncated"

    class RunsCode:
        def __reduce__(self):
            return (os.system, ("echo pwned > " + str(tmp_path / "pwned.txt"),))

    (tmp_path / "evil.pt").write_bytes(pickle.dumps({"config": {}, "model": RunsCode()}))
    cases["evil.pt"] = "refused"
    torch.save({"config": {}, "model": RunsCode()}, tmp_path / "evil_zip.pt")   # torch's own format
    cases["evil_zip.pt"] = "refused"
    torch.save({"format": "interfuser_lite/checkpoint-v0", "config": TINY.to_dict(), "model": {}},
               tmp_path / "old.pt")
    cases["old.pt"] = "format"
    cfg = TINY.to_dict()
    cfg["a_field_from_the_future"] = 1
    torch.save({"config": cfg, "model": InterFuserLite(TINY).state_dict()}, tmp_path / "future.pt")
    cases["future.pt"] = "another version"
    for name, what in cases.items():
        with pytest.raises(ValueError) as err:
            load_checkpoint(tmp_path / name)
        msg = str(err.value)
        assert str(tmp_path / name) in msg and what in msg, msg
        assert "interfuser_lite train" in msg and "weights_only=False" not in msg, msg
        assert "\n" not in msg
    assert not (tmp_path / "pwned.txt").exists()
    load_checkpoint(good)   # and the good one still loads


def test_a_bad_checkpoint_on_the_cli_is_one_line(tmp_path, capsys):
    from interfuser_lite.__main__ import main

    (tmp_path / "random.pt").write_bytes(b"\x00garbage" * 50)
    code = main(["drive", "--town", "town05", "--route", "short-00", "--agent", "interfuser",
                 "--checkpoint", str(tmp_path / "random.pt"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "random.pt" in err and "not a PyTorch checkpoint" in err


def test_cli_registers_train_command():
    from interfuser_lite.__main__ import build_parser

    args = build_parser().parse_args(["train", "--data", "d", "--val", "v", "--epochs", "2", "--out", "runs/x",
                                      "--resume", "--batch-size", "8", "--lr", "1e-4", "--max-steps", "7",
                                      "--workers", "0", "--view-mask", "--sensors", "F+LR"])
    assert args.func is cli._run_cli and args.epochs == 2 and args.max_steps == 7 and args.view_mask


def test_cli_reports_missing_data_in_one_line(capsys):
    from interfuser_lite.__main__ import main

    assert main(["train", "--data", "/nonexistent/set"]) == 2
    err = capsys.readouterr().err
    assert "manifest.json" in err and "Traceback" not in err


def test_torchrun_two_cpu_processes(tmp_path):
    """DDP with gloo: two processes train a few steps and rank 0 writes the run directory."""
    script = tmp_path / "ddp_run.py"
    script.write_text(SYNTHETIC_SOURCE + textwrap.dedent(f"""
        import json, os, sys
        import torch
        import torch.distributed as dist
        from interfuser_lite.training import trainer as T
        from interfuser_lite.training.config import TrainConfig
        cfg = TrainConfig(out={str(tmp_path / 'run')!r}, epochs=1, batch_size=2, workers=0, log_every=1,
                          max_steps=3, device="cpu", model_overrides={TINY_OVERRIDES!r})
        seen = []
        orig = T.train_step
        def spy(model, batch, opt, clip, *rest):
            seen.append(type(model).__name__)
            return orig(model, batch, opt, clip, *rest)
        T.train_step = spy
        result = T.train(cfg, SyntheticDataset(16), SyntheticDataset(2, seed=1))
        # one write per rank: torchrun's workers write unbuffered, so print's pieces could interleave
        os.write(1, ("RESULT " + json.dumps({{"steps": result["steps"], "model": seen[0]}}) + "\\n").encode())
    """))
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    env.pop("RANK", None)
    # `python -m torch.distributed.run` is torchrun; --standalone picks a free port
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    results = [json.loads(line.split("RESULT ", 1)[1]) for line in proc.stdout.splitlines() if "RESULT " in line]
    assert len(results) == 2  # both ranks finished
    assert all(r["steps"] == 3 and r["model"] == "DistributedDataParallel" for r in results)
    assert (tmp_path / "run" / "last.pt").exists()
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["world_size"] == 2


def test_single_process_never_touches_the_process_group(tmp_path, monkeypatch):
    import torch.distributed as dist

    for var in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(var, raising=False)

    def boom(*a, **k):
        raise AssertionError("init_process_group called in a single-process run")

    monkeypatch.setattr(dist, "init_process_group", boom)
    T.train(tiny_config(tmp_path, max_steps=1), SyntheticDataset(4))
    assert not dist.is_initialized()


SAMPLE = REPO / "datasets" / "sample"


@pytest.mark.skipif(not (SAMPLE / "manifest.json").exists(), reason="the committed sample data set is not there")
def test_cli_trains_on_the_real_sample_data_set(tmp_path):
    """The CLI end to end on MinitownDataset (the committed 100-frame sample): 2 steps + validation."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "interfuser_lite", "train", "--data", str(SAMPLE), "--val", str(SAMPLE),
           "--out", str(out), "--max-steps", "2", "--batch-size", "4", "--workers", "0", "--threads", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300,
                          env=dict(os.environ, INTERFUSER_FAST="0"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics[-1]["step"] == 2 and metrics[-1]["frames"] > 0 and metrics[-1]["objects"] > 0
    load_checkpoint(out / "model.pt")


@pytest.mark.skipif(not (SAMPLE / "manifest.json").exists(), reason="the committed sample data set is not there")
def test_data_with_another_goal_rule_is_refused_with_the_fix(tmp_path):
    from interfuser_lite.data import MinitownDataset

    sample = MinitownDataset(SAMPLE)
    have = sample.manifest["config"].get("goal_lookahead_m", 0.0)
    cfg = tiny_config(tmp_path, max_steps=1, model_overrides=dict(TINY_OVERRIDES, goal_lookahead_m=have + 20.0))
    with pytest.raises(ValueError, match="--goal-lookahead-m") as err:
        T.train(cfg, sample)
    assert "--data" in str(err.value) and not (tmp_path / "run").exists()


def test_stop_after_min_ends_the_run_on_time(tmp_path):
    # the clock-driven run asks the one schedule at the step its clock has reached (a float)
    warm = int(recipe.WARMUP_FRACTION * 700)
    assert recipe.lr_factor(warm - 1.0, 700, warm) == pytest.approx(1.0)
    assert recipe.lr_factor(0.5 * warm, 700, warm) < 0.6
    assert recipe.lr_factor(700.0, 700, warm) == pytest.approx(recipe.MIN_LR_FRACTION)
    assert recipe.schedule_progress(10, 100, elapsed_s=30, stop_after_s=60) == 0.5  # the clock is further along
    assert recipe.schedule_progress(80, 100, elapsed_s=30, stop_after_s=60) == 0.8
    result = T.train(tiny_config(tmp_path, epochs=1000, stop_after_min=0.05), SyntheticDataset(8))
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert 0 < result["steps"] < 2000 and metrics[-1]["time_s"] < 3 * 60 * 0.05 + 5


def test_committed_pretrained_checkpoint_loads():
    """datasets/pretrained/interfuser_lite.pt: small, weights_only, the lite preset (its waypoint head also
    reading the goal after the target), with its metrics."""
    assert PRETRAINED_PATH.stat().st_size <= 20 * 2**20
    model = load_checkpoint()
    assert not model.training and model.cfg == PRESETS["lite"].replace(goal_points=2)
    assert model.metrics["frames"] == 2000 and 0 < model.metrics["waypoint_l1_m"] < 2
    batch = {k: v[None] for k, v in SyntheticDataset(1)[0].items()}
    with torch.no_grad():
        out = model(batch)
    assert out["waypoints"].shape == (1, 10, 2) and torch.isfinite(out["density"]).all()
    assert out["waypoints"][0, -1, 0] > 5  # a trained model drives forward (20 m along the path)
    # the goal-20-m experiment beside it: the same weights' shapes, its goal rule in its config
    experiment = load_checkpoint(PRETRAINED_PATH.parent / "v3-goal20" / "interfuser_lite.pt")
    assert experiment.cfg == PRESETS["lite"].replace(goal_lookahead_m=20.0)


def test_validate_command_scores_the_pretrained_checkpoint_on_the_sample(tmp_path, capsys):
    from interfuser_lite.__main__ import main

    out = tmp_path / "metrics.json"
    assert main(["validate", "--data", str(SAMPLE), "--batch-size", "25", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(out.read_text()) and printed["frames"] == 100
    assert 0 < printed["detection_recall_vehicle"] <= 1 and printed["waypoint_l1_m"] > 0
    assert main(["validate", "--data", str(tmp_path / "nothing")]) == 2
    assert "make data" in capsys.readouterr().err
