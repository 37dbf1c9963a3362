"""--init-partial (training/fine_tune.py): an ablation variant starts from the shipped checkpoint's weights
wherever it has them - what `reproduce`'s fine-tuned protocol trains every row from."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from interfuser_lite.model import CHECKPOINT_FORMAT, PRESETS, PRETRAINED_PATH, InterFuserLite, read_checkpoint
from interfuser_lite.training import fine_tune
from interfuser_lite.training import trainer as T
from interfuser_lite.training.config import TrainConfig

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
SHIPPED = read_checkpoint(PRETRAINED_PATH)
SHIPPED_CFG = PRESETS["lite"].replace(goal_points=SHIPPED["config"]["goal_points"],
                                      goal_lookahead_m=SHIPPED["config"]["goal_lookahead_m"])
TINY = dict(d_model=32, n_heads=2, ffn_dim=64, density_hidden=32, lite_widths=(8, 16, 24), lite_stem=8,
            n_encoder_layers=1, n_decoder_layers=1)


def variant(**overrides) -> InterFuserLite:
    torch.manual_seed(0)
    return InterFuserLite(SHIPPED_CFG.replace(**overrides))


def test_the_full_model_loads_every_tensor_of_the_shipped_checkpoint():
    model = variant()
    report = fine_tune.init_partial(model, PRETRAINED_PATH)
    assert report.kept_initialised == () and report.dropped == ()
    assert set(report.loaded) == set(SHIPPED["model"])
    assert all(torch.equal(v, SHIPPED["model"][k].float()) for k, v in model.state_dict().items())


def test_a_variant_without_lidar_drops_its_branch_and_keeps_the_reshaped_embedding_initialised():
    fresh = variant(sensors=("front",)).state_dict()
    model = variant(sensors=("front",))
    report = fine_tune.init_partial(model, PRETRAINED_PATH)
    assert report.summary()["dropped_modules"] == ["lidar_backbone", "lidar_proj"]
    assert set(report.dropped) == {k for k in SHIPPED["model"] if k.startswith(("lidar_backbone.", "lidar_proj."))}
    # one sensor embedding row instead of two: another shape, so its own initialisation, untouched
    assert report.kept_initialised == ("sensor_embedding.weight",)
    state = model.state_dict()
    assert torch.equal(state["sensor_embedding.weight"], fresh["sensor_embedding.weight"])
    for name in report.loaded:   # everything else the variant shares is the checkpoint's: buffers included
        assert torch.equal(state[name], SHIPPED["model"][name].float()), name
    assert any(name.endswith("running_mean") for name in report.loaded)
    assert report.line().endswith(f"1 kept at initialisation (sensor_embedding.weight), {len(report.dropped)} "
                                  "dropped (lidar_backbone, lidar_proj)")


def test_a_variant_without_embeddings_drops_the_sensor_embedding():
    report = fine_tune.init_partial(variant(use_sensor_embedding=False, use_position_encoding=False),
                                    PRETRAINED_PATH)
    assert report.dropped == ("sensor_embedding.weight",) and report.kept_initialised == ()


def test_a_checkpoint_of_another_size_is_refused_not_silently_skipped():
    with pytest.raises(ValueError, match="init-partial.*fills only [0-9]+% of this model.*preset"):
        fine_tune.init_partial(InterFuserLite(PRESETS["lite"].replace(**TINY)), PRETRAINED_PATH)


def test_init_from_and_init_partial_together_are_refused(tmp_path):
    with pytest.raises(ValueError, match="--init-from and --init-partial"):
        TrainConfig(out=str(tmp_path), init_from="a.pt", init_partial="b.pt")


def test_train_starts_from_the_partial_load_and_logs_it(tmp_path):
    """Through train(): a one-camera tiny variant of a tiny checkpoint; the first step sees the checkpoint's
    weights in every tensor the two share (the spy reads them before the step)."""
    full = InterFuserLite(PRESETS["lite"].replace(**TINY, goal_points=2))
    ckpt = tmp_path / "tiny.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "config": full.cfg.to_dict(), "model": full.state_dict()}, ckpt)
    seen = {}
    real_step = T.train_step

    def spy(model, *args, **kwargs):
        seen.setdefault("weights", {k: v.detach().clone() for k, v in model.state_dict().items()})
        return real_step(model, *args, **kwargs)

    T.train_step = spy
    try:
        cfg = TrainConfig(data=str(REPO / "datasets" / "sample"), out=str(tmp_path / "run"), epochs=1, batch_size=2,
                          workers=0, max_steps=1, device="cpu", init_partial=str(ckpt),
                          model_overrides=dict(TINY, goal_points=2, sensors=["front"]))
        T.train(cfg)
    finally:
        T.train_step = real_step
    start, shipped = seen["weights"], full.state_dict()
    shared = [k for k in start if k in shipped and start[k].shape == shipped[k].shape]
    assert len(shared) > 50 and all(torch.equal(start[k], shipped[k]) for k in shared)
    log = (tmp_path / "run" / "log.txt").read_text()
    assert f"--init-partial {ckpt}" in log and "(lidar_backbone, lidar_proj)" in log
