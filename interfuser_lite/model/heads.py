"""Prediction heads (paper section 3.2, "Prediction headers"): waypoints, density map, traffic.

Each head reads only its own decoder queries, so the three outputs are decoded
independently from one shared fused representation.
"""
from __future__ import annotations

import torch
import torch.nn as nn


class WaypointHead(nn.Module):
    """One-layer GRU over the L waypoint queries; h0 = linear embedding of the goal point (or, with
    goal_points = 2, of the goal and the one after it, which says where a junction leads).

    Step t reads query t and the hidden state of step t-1 and predicts the displacement
    from waypoint t-1 to waypoint t (waypoint 0 is the ego origin); the waypoints are the
    cumulative sum of the displacements (paper: "we first predict each step's differential
    displacement and then recover the exact position by accumulation").
    """

    def __init__(self, d: int, hidden: int = 64, initial_step_m: float = 2.0, goal_scale_m: float = 50.0,
                 goal_points: int = 1):
        super().__init__()
        self.goal_scale_m = goal_scale_m  # goal [m] / this keeps h0 O(1): the GRU carries h0 unsquashed
        self.goal_embedding = nn.Linear(2 * goal_points, hidden)  # the paper's 64-d GPS goal embedding
        self.gru = nn.GRU(d, hidden, num_layers=1, batch_first=True)
        self.to_displacement = nn.Linear(hidden, 2)
        # Start from "straight ahead, one waypoint spacing per step": the labels are 2 m
        # apart along the path, so the initial error is the path's bend only. From a zero
        # start the first L_pt gradients are ~50x the others' and Adam's second-moment
        # estimate (beta2 = 0.999) keeps the other tasks' steps small for ~1000 steps.
        with torch.no_grad():
            self.to_displacement.bias.copy_(torch.tensor([initial_step_m, 0.0]))

    def displacements(self, queries: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """queries: (B, L, D); goal: (B, 2 * goal_points) [m] ego frame. Returns (B, L, 2) [m] step displacements."""
        h0 = self.goal_embedding(goal / self.goal_scale_m).unsqueeze(0)  # (1, B, hidden): one layer
        out, _ = self.gru(queries, h0)  # (B, L, hidden)
        return self.to_displacement(out)  # (B, L, 2)

    def forward(self, queries: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Returns waypoints (B, L, 2) [m], ego frame (x forward, y left)."""
        return torch.cumsum(self.displacements(queries, goal), dim=1)  # (B, L, 2)


class DensityHead(nn.Module):
    """3-layer MLP with ReLU from each density query to 7 channels.

    Channel 0 (probability) goes through a sigmoid; channels 1-6 (offset x, offset y,
    heading, half-length, half-width, speed, normalised as in labels.DENSITY_META_SCALE)
    stay linear, because offsets and headings are signed. (The reference puts all seven
    through a sigmoid, which cannot output a negative offset.)
    """

    def __init__(self, d: int, hidden: int, channels: int = 7):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(d, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, channels)
        )

    def forward(self, queries: torch.Tensor, grid: int) -> torch.Tensor:
        """queries: (B, R*R, D), query q = i * R + j. Returns (B, R, R, 7): [b, i, j] = row i, column j.

        Row i has its centre 17.5 - i m ahead of the ego (row 0 the far edge), column j its
        centre j - 9.5 m to the right (column 0 the left edge) - docs/DESIGN.md section 3.
        """
        B, Q, D = queries.shape
        out = self.mlp(queries)  # (B, R*R, 7)
        out = torch.cat([torch.sigmoid(out[..., :1]), out[..., 1:]], dim=-1)
        return out.view(B, grid, grid, -1)  # (B, R, R, 7), row-major: q = i * R + j


class TrafficHead(nn.Module):
    """One linear layer from the traffic query to 3 logits [light not green, stop sign, junction]."""

    def __init__(self, d: int, n_out: int = 3):
        super().__init__()
        self.linear = nn.Linear(d, n_out)

    def forward(self, query: torch.Tensor) -> torch.Tensor:
        """query: (B, D). Returns logits (B, 3); sigmoid gives the probabilities."""
        return self.linear(query)
