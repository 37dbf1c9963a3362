"""InterFuserLite: shapes for every preset and ablation, masks, dropped sensors, heads, errors."""
from __future__ import annotations

import pytest
import torch

from interfuser_lite.model import (
    PAPER_PARAMETERS,
    PRESETS,
    SENSOR_SUBSETS,
    InterFuserLite,
    ModelConfig,
    count_parameters,
)
from interfuser_lite.model.fusion import Attention, sine_position_2d
from interfuser_lite.model.heads import WaypointHead

torch.set_num_threads(1)

# A narrow lite config so that gradient tests run in milliseconds; same grids as lite.
TINY = PRESETS["lite"].replace(d_model=32, n_heads=2, ffn_dim=64, density_hidden=32, lite_widths=(8, 16, 24),
                               lite_stem=8)


def make_batch(cfg: ModelConfig, B: int = 2, seed: int = 0, sensors=None) -> dict:
    g = torch.Generator().manual_seed(seed)
    names = cfg.sensors if sensors is None else sensors
    batch = {s: torch.randn(B, 3, cfg.input_size(s), cfg.input_size(s), generator=g) for s in names}
    batch["goal"] = torch.randn(B, 2, generator=g) * 10
    return batch


def check_output(out: dict, B: int) -> None:
    assert out["waypoints"].shape == (B, 10, 2)
    assert out["density"].shape == (B, 20, 20, 7)
    assert out["traffic"].shape == (B, 3)
    prob = out["density"][..., 0]
    assert torch.all((prob > 0) & (prob < 1)), "channel 0 is a probability (sigmoid)"
    for v in out.values():
        if torch.is_tensor(v):
            assert torch.isfinite(v).all()


def test_lite_preset_shapes_and_tokens():
    model = InterFuserLite(PRESETS["lite"]).eval()
    # docs/DESIGN.md section 2: front 7x7, left/right/focus 4x4, LiDAR 7x7, + one global token per view
    assert model.grids == {"front": (7, 7), "left": (4, 4), "right": (4, 4), "focus": (4, 4), "lidar": (7, 7)}
    assert model.n_tokens == 49 + 3 * 16 + 49 + 5
    with torch.no_grad():
        check_output(model(make_batch(PRESETS["lite"], B=3)), 3)


ABLATIONS = {
    **{f"sensors={k}": dict(sensors=v) for k, v in SENSOR_SUBSETS.items()},
    "no_sensor_pos_embedding": dict(use_sensor_embedding=False, use_position_encoding=False),
    "concat_views": dict(concat_views=True),
    "concat_views_F+LR": dict(concat_views=True, sensors=SENSOR_SUBSETS["F+LR"]),
    "view_mask": dict(view_mask=True),
}


@pytest.mark.parametrize("name", list(ABLATIONS))
def test_ablation_shapes(name):
    cfg = TINY.replace(**ABLATIONS[name])
    model = InterFuserLite(cfg).eval()
    with torch.no_grad():
        out = model(make_batch(cfg, B=2), return_attention=True)
    check_output(out, 2)
    layout = out["token_layout"]
    assert list(layout) == list(cfg.views)
    assert max(v["stop"] for v in layout.values()) == model.n_tokens
    assert all(a.shape == (2, 411, model.n_tokens) for a in out["attention"])
    if cfg.concat_views:
        assert layout["rgb"]["grid"] == (7, 21)  # left|front|right, each 112 px wide


def test_paper_preset_parameter_count():
    model = InterFuserLite(PRESETS["paper"])
    n = count_parameters(model)
    print(f"paper preset: {n:,} parameters; paper: {PAPER_PARAMETERS:,} ({n / PAPER_PARAMETERS - 1:+.2%})")
    assert abs(n / PAPER_PARAMETERS - 1) < 0.10
    assert model.grids["front"] == (7, 7) and model.grids["left"] == (4, 4) and model.grids["lidar"] == (7, 7)
    assert model.camera_backbone.out_channels == 2048 and model.lidar_backbone.out_channels == 512
    with torch.no_grad():  # one frame at the paper's input sizes (about 0.6 s on one thread)
        check_output(model.eval()(make_batch(PRESETS["paper"], B=1)), 1)


def test_attention_weights_are_exposed_and_match_fast_path():
    model = InterFuserLite(TINY).eval()
    batch = make_batch(TINY, B=2)
    with torch.no_grad():
        fast = model(batch)
        slow = model(batch, return_attention=True)
    for k in ("waypoints", "density", "traffic"):
        torch.testing.assert_close(fast[k], slow[k], atol=1e-5, rtol=1e-4)
    assert len(slow["attention"]) == TINY.n_decoder_layers
    for att in slow["attention"]:
        torch.testing.assert_close(att.sum(-1), torch.ones(2, 411))  # softmax rows
    assert slow["query_layout"] == {"waypoints": (0, 10), "density": (10, 410), "traffic": (410, 411)}


def test_shared_queries_give_each_samples_decoder_result_and_gradient():
    # The model hands the decoder its learned queries once, (1, Q, D), not B copies: the first
    # layer's self-attention is the same for every sample. Outputs and gradients must not change.
    torch.manual_seed(0)
    model = InterFuserLite(TINY).train()
    queries = torch.randn(411, TINY.d_model, requires_grad=True)
    memory = torch.randn(3, model.n_tokens, TINY.d_model)
    shared, _ = model.decoder(queries[None], memory)
    (g_shared,) = torch.autograd.grad(shared.square().sum(), queries)
    copies, _ = model.decoder(queries.expand(3, -1, -1), memory)
    (g_copies,) = torch.autograd.grad(copies.square().sum(), queries)
    assert shared.shape == (3, 411, TINY.d_model)
    torch.testing.assert_close(shared, copies, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(g_shared, g_copies, atol=1e-4, rtol=1e-4)
    # With dropout in training every sample draws its own mask, so the queries are not shared.
    noisy = InterFuserLite(TINY.replace(dropout=0.5)).train()
    batch = make_batch(TINY, B=1)
    twice = {k: v.expand(2, *v.shape[1:]) for k, v in batch.items()}
    seen = []
    noisy.decoder.layers[0].self_attn.register_forward_hook(lambda m, args, out: seen.append(args[0].shape[0]))
    noisy(twice)
    noisy.eval()(twice)
    assert seen == [2, 1]


def test_attention_mask_matches_readable_path():
    torch.manual_seed(0)
    attn = Attention(16, 2).eval()
    x = torch.randn(2, 5, 16)
    mask = torch.tensor([[1, 1, 0, 0, 0]] * 2 + [[0, 0, 1, 1, 1]] * 3, dtype=torch.bool)
    fast, _ = attn(x, mask=mask)
    slow, w = attn(x, mask=mask, need_weights=True)
    torch.testing.assert_close(fast, slow, atol=1e-6, rtol=1e-5)
    assert torch.all(w[:, :2, 2:] == 0) and torch.all(w[:, 2:, :2] == 0)


def _encoder_grad(cfg: ModelConfig, out_view: str, in_view: str) -> torch.Tensor:
    """|d(encoder tokens of out_view) / d(input image in_view)|, summed."""
    torch.manual_seed(0)
    model = InterFuserLite(cfg).eval()  # eval: BatchNorm uses running statistics, no batch coupling
    batch = make_batch(cfg, B=1)
    batch[in_view].requires_grad_(True)
    memory = model.encoder(model.tokens(batch), model.encoder_mask)
    span = model.token_layout()[out_view]
    memory[:, span["start"] : span["stop"]].sum().backward()
    return batch[in_view].grad.abs().sum()


@pytest.mark.parametrize("out_view,in_view", [("front", "left"), ("lidar", "front"), ("focus", "lidar")])
def test_view_mask_blocks_attention_between_views(out_view, in_view):
    assert _encoder_grad(TINY.replace(view_mask=True), out_view, in_view) == 0
    assert _encoder_grad(TINY.replace(view_mask=False), out_view, in_view) > 0
    assert _encoder_grad(TINY.replace(view_mask=True), out_view, out_view) > 0  # within a view it flows


def test_view_mask_is_block_diagonal_with_global_tokens_in_their_view():
    model = InterFuserLite(TINY.replace(view_mask=True))
    mask = model.encoder_mask
    for view, span in model.token_layout().items():
        s, e = span["start"], span["stop"]
        assert mask[s:e, s:e].all()
        assert not mask[s:e, :s].any() and not mask[s:e, e:].any()
    assert InterFuserLite(TINY).encoder_mask is None


@pytest.mark.parametrize("subset", ["F", "F+Li", "F+LR", "F+LR+Fc", "F+LR+Li"])
def test_dropped_sensor_is_really_dropped(subset):
    cfg = TINY.replace(sensors=SENSOR_SUBSETS[subset])
    model = InterFuserLite(cfg).train()  # train mode too: no BatchNorm statistic may leak it in
    batch = make_batch(cfg, B=2, sensors=PRESETS["lite"].sensors)  # every sensor present
    dropped = [s for s in PRESETS["lite"].sensors if s not in cfg.sensors]
    torch.manual_seed(1)
    out_a = model(batch)
    for s in dropped:
        batch[s] = torch.randn_like(batch[s]) * 5
    torch.manual_seed(1)
    out_b = model(batch)
    for k in out_a:
        torch.testing.assert_close(out_a[k], out_b[k], rtol=0, atol=0)
    for s in dropped:  # and it is not required either
        del batch[s]
    model(batch)
    # ...whereas changing a used sensor does change the output
    batch["front"] = batch["front"] + 1.0
    assert not torch.equal(model(batch)["density"], out_a["density"])


def test_gru_head_accumulates_displacements():
    torch.manual_seed(0)
    head = WaypointHead(d=16, hidden=64)
    queries, goal = torch.randn(3, 10, 16), torch.randn(3, 2)
    disp = head.displacements(queries, goal)
    wps = head(queries, goal)
    torch.testing.assert_close(wps[:, 0], disp[:, 0])
    torch.testing.assert_close(wps[:, 1:] - wps[:, :-1], disp[:, 1:], atol=1e-6, rtol=1e-5)
    # the goal sets h0, so it changes the waypoints
    assert not torch.allclose(head(queries, goal + 10.0), wps)


def test_goal_changes_waypoints_only():
    model = InterFuserLite(TINY).eval()
    batch = make_batch(TINY, B=1)
    with torch.no_grad():
        a = model(batch)
        batch["goal"] = batch["goal"] + 20.0
        b = model(batch)
    assert not torch.allclose(a["waypoints"], b["waypoints"])
    torch.testing.assert_close(a["density"], b["density"])
    torch.testing.assert_close(a["traffic"], b["traffic"])


def test_wrong_image_size_names_expected_shape():
    model = InterFuserLite(TINY)
    batch = make_batch(TINY, B=2)
    batch["front"] = torch.randn(2, 3, 100, 100)
    with pytest.raises(ValueError, match=r"'front'.*\('B', 3, 112, 112\).*\(2, 3, 100, 100\)"):
        model(batch)
    batch = make_batch(TINY, B=2)
    batch["left"] = torch.randn(3, 3, 64, 64)  # batch size disagrees
    with pytest.raises(ValueError, match="left"):
        model(batch)
    batch = make_batch(TINY, B=2)
    batch["lidar"] = batch["lidar"].to(torch.uint8)
    with pytest.raises(ValueError, match="float"):
        model(batch)


def test_missing_sensor_is_a_clear_error():
    model = InterFuserLite(TINY)
    batch = make_batch(TINY, B=2)
    del batch["left"]
    with pytest.raises(ValueError, match=r"missing 'left'.*\('B', 3, 64, 64\)"):
        model(batch)
    with pytest.raises(ValueError, match="dict"):
        model(torch.zeros(1))


def test_config_round_trip_and_validation():
    cfg = PRESETS["lite"].replace(sensors=("lidar", "front"), view_mask=True)
    assert cfg.sensors == ("front", "lidar")  # canonical token order
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="sensors"):
        ModelConfig(sensors=("front", "rear"))
    with pytest.raises(ValueError, match="front"):
        ModelConfig(sensors=("lidar",))
    with pytest.raises(ValueError, match="divisible"):
        ModelConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="unknown"):
        ModelConfig.from_dict({"d_model": 64, "wings": 2})
    with pytest.raises(ValueError, match="stride"):
        InterFuserLite(ModelConfig(front_size=120))


def test_sine_position_encoding():
    pe = sine_position_2d(7, 7, 32)
    assert pe.shape == (49, 32)
    assert pe.abs().max() <= 1.0
    # distinct positions get distinct codes; rows share the first half, columns the second
    assert torch.cdist(pe, pe).add(torch.eye(49)).min() > 1e-3
    torch.testing.assert_close(pe[0, :16], pe[6, :16])  # same row 0, different columns
    torch.testing.assert_close(pe[0, 16:], pe[42, 16:])  # same column 0, different rows
