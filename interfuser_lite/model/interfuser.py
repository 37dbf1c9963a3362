"""InterFuserLite: backbones -> tokens -> fusion encoder -> query decoder -> heads.

Paper Section 3.2 (Fig. 2), read top to bottom in `forward`:
1. each camera view goes through the shared camera ResNet, the LiDAR BEV through its own;
2. a 1x1 convolution maps each feature map to d channels; its cells become tokens, plus
   one global token per view (the mean of its cells, as in the reference);
3. a fixed 2D sine position encoding and a learnable sensor embedding are added to every
   token (paper eq. 1: v = z + s + e); all views are concatenated into one sequence;
4. the encoder fuses them; the decoder's 411 queries (10 waypoint, 400 density, 1 traffic)
   read from the fused tokens;
5. three heads turn the queries into waypoints, the density map and the traffic logits.

Token order in the encoder sequence: for each view of `cfg.views` in order, its h*w
spatial tokens (row-major) and then its global token; `token_layout()` gives the ranges.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .backbone import make_backbone
from .config import ModelConfig
from .fusion import Decoder, Encoder, sine_position_2d
from .heads import DensityHead, TrafficHead, WaypointHead

SMALL_VIEWS = ("left", "right", "focus")  # the camera views with the smaller crop


class InterFuserLite(nn.Module):
    """The InterFuser model, any size (see `PRESETS`). forward(batch) -> dict of predictions."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        D = cfg.d_model
        sensors = cfg.sensors
        lite = dict(lite_widths=cfg.lite_widths, lite_blocks=cfg.lite_blocks, lite_stem=cfg.lite_stem)

        # --- backbones and 1x1 projections to d (every config has the front camera)
        self.camera_backbone = make_backbone(cfg.camera_backbone, **lite)
        self.camera_proj = nn.Conv2d(self.camera_backbone.out_channels, D, 1)
        self.lidar_backbone = None
        if "lidar" in sensors:
            self.lidar_backbone = make_backbone(cfg.lidar_backbone, **lite)
            self.lidar_proj = nn.Conv2d(self.lidar_backbone.out_channels, D, 1)

        # --- token grid of every view, e.g. lite: front 7x7, left/right/focus 4x4, lidar 7x7
        self.grids: dict[str, tuple[int, int]] = {}
        for view in cfg.views:
            backbone = self.lidar_backbone if view == "lidar" else self.camera_backbone
            s = backbone.stride
            size = cfg.front_size if view == "rgb" else cfg.input_size(view)
            if size % s:
                raise ValueError(f"{view} input size {size} px is not a multiple of the backbone stride {s}")
            self.grids[view] = (size // s, 3 * size // s) if view == "rgb" else (size // s, size // s)

        # --- per-token constants: which view it belongs to, global or not, its sine position
        views, is_global, position = [], [], []
        for v, view in enumerate(cfg.views):
            h, w = self.grids[view]
            views += [v] * (h * w + 1)
            is_global += [False] * (h * w) + [True]
            position += [sine_position_2d(h, w, D), torch.zeros(1, D)]  # the global token has no cell
        token_view = torch.tensor(views)  # (N,)
        self.register_buffer("token_view", token_view, persistent=False)
        self.register_buffer("token_is_global", torch.tensor(is_global), persistent=False)
        self.register_buffer("token_position", torch.cat(position), persistent=False)  # (N, D)
        # "No attn btw views": a token may attend only to tokens of its own view (TransFuser-like).
        mask = token_view[:, None] == token_view[None, :] if cfg.view_mask else None  # (N, N) bool
        self.register_buffer("encoder_mask", mask, persistent=False)
        self.n_tokens = len(views)

        # --- learnable embeddings
        self.sensor_embedding = nn.Embedding(len(cfg.views), D) if cfg.use_sensor_embedding else None
        self.global_embedding = nn.Parameter(torch.zeros(D))  # marks a view's global token
        L, R = cfg.n_waypoints, cfg.density_size
        self.n_queries = L + R * R + 1
        query_type = torch.tensor([0] * L + [1] * (R * R) + [2])  # waypoint, density, traffic
        self.register_buffer("query_type", query_type, persistent=False)
        self.query_type_embedding = nn.Embedding(3, D)
        self.query_position = nn.Parameter(torch.zeros(self.n_queries, D))  # learnable, paper 3.2
        density_sine = torch.zeros(self.n_queries, D)
        density_sine[L : L + R * R] = sine_position_2d(R, R, D)  # query L + i*R + j is cell (i, j)
        self.register_buffer("query_sine", density_sine, persistent=False)
        for p in (self.global_embedding, self.query_position):
            nn.init.normal_(p, std=0.02)

        # --- transformer and heads
        layer_args = (D, cfg.n_heads, cfg.ffn_dim, cfg.dropout, cfg.attention_dropout)
        self.encoder = Encoder(cfg.n_encoder_layers, *layer_args)
        self.decoder = Decoder(cfg.n_decoder_layers, *layer_args)
        self.waypoint_head = WaypointHead(D, cfg.gru_hidden, cfg.waypoint_spacing_m, cfg.goal_scale_m, cfg.goal_points)
        self.density_head = DensityHead(D, cfg.density_hidden, cfg.density_channels)
        self.traffic_head = TrafficHead(D, cfg.n_traffic)

    # ------------------------------------------------------------------ inputs
    def expected_inputs(self) -> dict[str, tuple]:
        """The batch keys this config reads and their shapes ("B" = any batch size)."""
        shapes = {s: ("B", 3, self.cfg.input_size(s), self.cfg.input_size(s)) for s in self.cfg.sensors}
        shapes["goal"] = ("B", 2)
        if self.cfg.goal_points == 2:
            shapes["goal_next"] = ("B", 2)
        return shapes

    def check_inputs(self, batch: dict) -> int:
        """Raise ValueError naming expected vs got for a missing or mis-shaped input. Returns B."""
        if not isinstance(batch, dict):
            raise ValueError(f"InterFuserLite takes a dict of tensors, got {type(batch).__name__}")
        B = None
        for key, shape in self.expected_inputs().items():
            if key not in batch:
                raise ValueError(
                    f"batch is missing '{key}' (sensors={list(self.cfg.sensors)}): expected a "
                    f"float tensor of shape {shape}; got keys {sorted(batch)}"
                )
            x = batch[key]
            if not torch.is_tensor(x) or not x.is_floating_point():
                raise ValueError(f"'{key}' must be a float tensor of shape {shape}, got {type(x).__name__} "
                                 f"{getattr(x, 'dtype', '')}")
            got = tuple(x.shape)
            B = got[0] if B is None and len(got) > 0 else B
            want = (B,) + shape[1:]
            if got != want:
                raise ValueError(f"'{key}': expected shape {shape} with B={B}, got {got}")
        return B

    def goal_input(self, batch: dict) -> torch.Tensor:
        """What the waypoint head embeds: goal (B, 2) [m] ego, or with goal_points = 2 [goal, goal_next] (B, 4)."""
        if self.cfg.goal_points == 1:
            return batch["goal"]
        return torch.cat([batch["goal"], batch["goal_next"]], dim=1)

    # ------------------------------------------------------------------ layout
    def token_layout(self) -> dict[str, dict]:
        """Where each view's tokens sit in the encoder sequence (and so in the attention's last axis).

        {view: {"start": s, "stop": e, "grid": (h, w), "global": g}}: tokens s .. s+h*w-1 are
        the feature-map cells in row-major order (row 0 = top of the image / far edge of the
        BEV), token g = e - 1 is the view's global token.
        """
        layout, start = {}, 0
        for view in self.cfg.views:
            h, w = self.grids[view]
            stop = start + h * w + 1
            layout[view] = {"start": start, "stop": stop, "grid": (h, w), "global": stop - 1}
            start = stop
        return layout

    def query_layout(self) -> dict[str, tuple[int, int]]:
        """Query index ranges [start, stop) in the decoder (attention's second axis)."""
        L, R = self.cfg.n_waypoints, self.cfg.density_size
        return {"waypoints": (0, L), "density": (L, L + R * R), "traffic": (L + R * R, L + R * R + 1)}

    # ------------------------------------------------------------------ forward
    def features(self, batch: dict) -> dict[str, torch.Tensor]:
        """Backbone + 1x1 projection per view: {view: (B, D, h, w)}."""
        cfg = self.cfg
        maps = {}
        if cfg.concat_views:
            S = cfg.front_size
            side = [F.interpolate(batch[v], size=(S, S), mode="bilinear", align_corners=False)
                    for v in ("left", "right")]
            rgb = torch.cat([side[0], batch["front"], side[1]], dim=3)  # (B, 3, S, 3S): left|front|right
            maps["rgb"] = self.camera_backbone(rgb)
        else:
            maps["front"] = self.camera_backbone(batch["front"])
        # One backbone call for the small views when their sizes agree (faster than three calls).
        small = [v for v in SMALL_VIEWS if v in cfg.views]
        if small and len({cfg.input_size(v) for v in small}) == 1:
            B = batch["front"].shape[0]
            out = self.camera_backbone(torch.cat([batch[v] for v in small], dim=0))  # (n*B, C, h, w)
            maps.update(zip(small, out.split(B, dim=0)))
        else:
            maps.update({v: self.camera_backbone(batch[v]) for v in small})
        if self.lidar_backbone is not None:
            maps["lidar"] = self.lidar_backbone(batch["lidar"])
        return {v: (self.lidar_proj if v == "lidar" else self.camera_proj)(maps[v]) for v in cfg.views}

    def tokens(self, batch: dict) -> torch.Tensor:
        """All views' tokens with position and sensor embeddings: (B, N, D)."""
        maps = self.features(batch)
        seq = []
        for view in self.cfg.views:
            B, D, h, w = maps[view].shape
            t = maps[view].flatten(2).transpose(1, 2)  # (B, h*w, D), row-major cells
            seq += [t, t.mean(dim=1, keepdim=True)]  # + (B, 1, D) global token
        x = torch.cat(seq, dim=1)  # (B, N, D)
        if self.cfg.use_position_encoding:
            x = x + self.token_position  # (N, D) broadcast over B; zero on global tokens
        if self.sensor_embedding is not None:
            x = x + self.sensor_embedding(self.token_view)  # (N, D)
        return x + self.token_is_global[:, None] * self.global_embedding

    def forward(self, batch: dict, return_attention: bool = False) -> dict:
        """batch: the inputs of `expected_inputs()` (normalised images, BEV, goal (B, 2) [m] ego, and
        goal_next (B, 2) [m] ego with goal_points = 2).

        Returns {"waypoints": (B, 10, 2) [m] ego frame, "density": (B, 20, 20, 7) [prob in
        (0, 1), meta normalised], "traffic": (B, 3) logits}; with return_attention also
        "attention": one (B, Q, N) tensor per decoder layer (cross-attention averaged over
        heads), "token_layout" and "query_layout" to map it back onto views and queries.
        """
        B = self.check_inputs(batch)
        memory = self.encoder(self.tokens(batch), self.encoder_mask)  # (B, N, D)
        # Every sample starts from the same learned queries, so the first decoder layer's self-attention
        # is shared by the batch (computed once) unless dropout would make it differ between samples;
        # without autograd it depends on the weights alone and is computed once for all calls.
        dropout = self.training and (self.cfg.dropout > 0 or self.cfg.attention_dropout > 0)
        if not dropout and not torch.is_grad_enabled():
            q, done = self.first_layer_queries(), True  # (1, Q, D)
        else:
            q = self.query_type_embedding(self.query_type) + self.query_position + self.query_sine  # (Q, D)
            q, done = (q.expand(B, -1, -1) if dropout else q[None]), False  # (B or 1, Q, D)
        q, attention = self.decoder(q, memory, need_weights=return_attention, first_self_done=done)  # (B, Q, D)
        L, R = self.cfg.n_waypoints, self.cfg.density_size
        out = {
            "waypoints": self.waypoint_head(q[:, :L], self.goal_input(batch)),  # (B, L, 2)
            "density": self.density_head(q[:, L : L + R * R], R),  # (B, R, R, 7)
            "traffic": self.traffic_head(q[:, L + R * R]),  # (B, 3)
        }
        if return_attention:
            out["attention"] = attention
            out["token_layout"] = self.token_layout()
            out["query_layout"] = self.query_layout()
        return out


    def first_layer_queries(self) -> torch.Tensor:
        """The learned queries after the first decoder layer's self-attention block, (1, Q, D):
        input-independent, so inference computes them once and keeps them while the weights they
        depend on stay equal to a copy taken then (compared at every call, about 80k numbers:
        tens of microseconds against milliseconds saved; a changed weight, however it was changed,
        recomputes them). The same arithmetic as the uncached path, so the same numbers."""
        layer = self.decoder.layers[0]
        sources = [self.query_type_embedding.weight, self.query_position, self.query_sine,
                   *layer.ln1.parameters(), *layer.self_attn.parameters()]
        cached = getattr(self, "_first_queries", None)
        if cached is None or not all(a.shape == b.shape and a.dtype == b.dtype and a.device == b.device
                                     and torch.equal(a, b) for a, b in zip(cached[0], sources)):
            with torch.no_grad():
                q = self.query_type_embedding(self.query_type) + self.query_position + self.query_sine
                cached = ([t.detach().clone() for t in sources], layer.self_block(q[None]))
            self._first_queries = cached
        return cached[1]


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
