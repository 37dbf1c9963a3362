"""The fusion transformer: 2D sine position encoding, attention, encoder and decoder.

Paper section 3.2. The encoder runs K standard layers of multi-head self-attention over
all sensor tokens at once - that is the fusion; the decoder runs K layers in which the
queries (10 waypoint, 400 density, 1 traffic) attend to each other and then to the
encoder's tokens (cross-attention). Layers are pre-norm (LayerNorm before each block, as
in GPT-2 / nanoGPT): it trains stably from scratch without a learning-rate warm-up
dance; the reference (DETR-style) is post-norm.

Attention has two paths: `F.scaled_dot_product_attention` (fast, fused) for training,
and the written-out softmax(q k^T / sqrt(d)) v when the caller wants the weights -
both compute the same numbers.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

SINE_TEMPERATURE = 10000.0  # wavelength base, as in "Attention is all you need" and DETR


def sine_position_2d(h: int, w: int, d: int) -> torch.Tensor:
    """Fixed 2D sinusoidal position encoding of an h x w grid. Returns (h * w, d), row-major.

    The first d/2 channels encode the row, the last d/2 the column, each as sin/cos pairs
    at d/4 geometric frequencies (DETR's PositionEmbeddingSine, normalize=True): positions
    are normalised to (0, 2 pi) so that a 4x4 and a 7x7 grid span the same phase range.
    """
    if d % 4:
        raise ValueError(f"d must be divisible by 4 for a 2D sine encoding, got {d}")
    n_freq = d // 4
    freqs = SINE_TEMPERATURE ** (torch.arange(n_freq, dtype=torch.float32) / n_freq)  # (d/4,)
    rows = (torch.arange(h, dtype=torch.float32) + 0.5) / h * 2 * math.pi  # (h,)
    cols = (torch.arange(w, dtype=torch.float32) + 0.5) / w * 2 * math.pi  # (w,)
    pr = rows[:, None] / freqs  # (h, d/4)
    pc = cols[:, None] / freqs  # (w, d/4)
    enc_r = torch.cat([pr.sin(), pr.cos()], dim=1)  # (h, d/2)
    enc_c = torch.cat([pc.sin(), pc.cos()], dim=1)  # (w, d/2)
    enc = torch.cat(
        [enc_r[:, None, :].expand(h, w, d // 2), enc_c[None, :, :].expand(h, w, d // 2)], dim=2
    )  # (h, w, d)
    return enc.reshape(h * w, d)  # (h*w, d), index = row * w + col


class Attention(nn.Module):
    """Multi-head attention of queries x over a context (self-attention when context is None)."""

    def __init__(self, d: int, n_heads: int, attention_dropout: float = 0.0):
        super().__init__()
        self.n_heads = n_heads
        self.q_proj = nn.Linear(d, d)
        self.kv_proj = nn.Linear(d, 2 * d)
        self.out_proj = nn.Linear(d, d)
        self.attention_dropout = attention_dropout

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        need_weights: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """x: (B, Q, D); context: (B, N, D) or None; mask: (Q, N) bool, True = may attend.

        Returns (B, Q, D) and, when need_weights, the attention (B, Q, N) averaged over heads.
        """
        context = x if context is None else context
        B, Q, D = x.shape
        N = context.shape[1]
        h = self.n_heads
        q = self.q_proj(x).view(B, Q, h, D // h).transpose(1, 2)  # (B, h, Q, D/h)
        k, v = self.kv_proj(context).split(D, dim=2)
        k = k.view(B, N, h, D // h).transpose(1, 2)  # (B, h, N, D/h)
        v = v.view(B, N, h, D // h).transpose(1, 2)  # (B, h, N, D/h)
        p_drop = self.attention_dropout if self.training else 0.0
        weights = None
        if need_weights:
            # The readable path: the same numbers as the fused kernel below.
            att = (q @ k.transpose(-2, -1)) / math.sqrt(D // h)  # (B, h, Q, N)
            if mask is not None:
                att = att.masked_fill(~mask, float("-inf"))
            att = att.softmax(dim=-1)
            weights = att.mean(dim=1)  # (B, Q, N), averaged over heads
            out = F.dropout(att, p_drop, self.training) @ v  # (B, h, Q, D/h)
        else:
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p_drop)
        out = out.transpose(1, 2).reshape(B, Q, D)  # (B, Q, D), heads side by side
        return self.out_proj(out), weights


class MLP(nn.Module):
    """The transformer's position-wise feed-forward block: Linear, GELU, Linear."""

    def __init__(self, d: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.fc1 = nn.Linear(d, hidden)
        self.fc2 = nn.Linear(hidden, d)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.fc2(F.gelu(self.fc1(x))))


class EncoderLayer(nn.Module):
    """x = x + SelfAttn(LN(x)); x = x + MLP(LN(x))."""

    def __init__(self, d: int, n_heads: int, ffn_dim: int, dropout: float, attention_dropout: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(d)
        self.attn = Attention(d, n_heads, attention_dropout)
        self.ln2 = nn.LayerNorm(d)
        self.mlp = MLP(d, ffn_dim, dropout)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.dropout(self.attn(self.ln1(x), mask=mask)[0])
        return x + self.mlp(self.ln2(x))


class DecoderLayer(nn.Module):
    """q = q + SelfAttn(LN(q)); q = q + CrossAttn(LN(q), memory); q = q + MLP(LN(q))."""

    def __init__(self, d: int, n_heads: int, ffn_dim: int, dropout: float, attention_dropout: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(d)
        self.self_attn = Attention(d, n_heads, attention_dropout)
        self.ln2 = nn.LayerNorm(d)
        self.cross_attn = Attention(d, n_heads, attention_dropout)
        self.ln3 = nn.LayerNorm(d)
        self.mlp = MLP(d, ffn_dim, dropout)
        self.dropout = nn.Dropout(dropout)

    def self_block(self, q: torch.Tensor) -> torch.Tensor:
        """q + SelfAttn(LN(q)): (B or 1, Q, D) -> the same shape."""
        return q + self.dropout(self.self_attn(self.ln1(q))[0])

    def forward(
        self, q: torch.Tensor, memory: torch.Tensor, need_weights: bool = False, self_done: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """q: (B, Q, D) queries, or (1, Q, D) queries shared by the whole batch; memory: (B, N, D)
        encoder tokens; self_done: q has been through `self_block` already (the model's cached
        first-layer queries). Returns q (B, Q, D) and the attention (B, Q, N) or None."""
        if not self_done:
            q = self.self_block(q)
        # Shared queries: their self-attention was computed once for the batch; from here on
        # each sample reads its own memory.
        q = q.expand(memory.shape[0], -1, -1)
        out, weights = self.cross_attn(self.ln2(q), context=memory, need_weights=need_weights)
        q = q + self.dropout(out)
        return q + self.mlp(self.ln3(q)), weights


class Encoder(nn.Module):
    """K encoder layers over all tokens, then a final LayerNorm. (B, N, D) -> (B, N, D)."""

    def __init__(self, n_layers: int, d: int, n_heads: int, ffn_dim: int, dropout: float, attention_dropout: float):
        super().__init__()
        self.layers = nn.ModuleList(
            [EncoderLayer(d, n_heads, ffn_dim, dropout, attention_dropout) for _ in range(n_layers)]
        )
        self.ln = nn.LayerNorm(d)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x, mask)
        return self.ln(x)


class Decoder(nn.Module):
    """K decoder layers, then a final LayerNorm. Returns (B, Q, D) and one (B, Q, N) per layer.

    The queries may come as (1, Q, D), shared by the batch (the model's learned queries): the
    first layer's self-attention then runs once instead of B times - the same numbers, a sixth
    less work per training step of the lite model (benchmarks/model.py).
    """

    def __init__(self, n_layers: int, d: int, n_heads: int, ffn_dim: int, dropout: float, attention_dropout: float):
        super().__init__()
        self.layers = nn.ModuleList(
            [DecoderLayer(d, n_heads, ffn_dim, dropout, attention_dropout) for _ in range(n_layers)]
        )
        self.ln = nn.LayerNorm(d)

    def forward(
        self, q: torch.Tensor, memory: torch.Tensor, need_weights: bool = False, first_self_done: bool = False
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """first_self_done: q has been through the first layer's `self_block` already."""
        attention = []
        for i, layer in enumerate(self.layers):
            q, weights = layer(q, memory, need_weights, self_done=first_self_done and i == 0)
            if need_weights:
                attention.append(weights)
        return self.ln(q), attention
