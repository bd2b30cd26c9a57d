"""Spatial-temporal encoder: per step GAT ⊕ safety field ⊕ ego state, then an LSTM.

Switches give the paper's ablations: ``use_gat=False`` replaces the graph attention by
an MLP over the nearest-first, zero-padded neighbour set; ``use_safety_field=False``
drops the field features; ``use_lstm=False`` encodes the last step only.
"""

from __future__ import annotations

import torch
from torch import nn

from rampbench.features.gat import GraphAttention
from rampbench.features.lstm import lstm_last_output
from rampbench.features.observation import EGO_DIM, FIELD_DIM, NODE_DIM, layout


class Encoder(nn.Module):
    """(..., T, feature_dim) -> (..., hidden); ``last_attention`` keeps the GAT weights.
    Written for any leading dimensions, so that :func:`rampbench.features.stacked.
    stack_modules` runs S seeds' encoders as one."""

    def __init__(
        self,
        n_neighbours: int,
        use_gat: bool = True,
        use_safety_field: bool = True,
        use_lstm: bool = True,
        gat_heads: int = 2,
        gat_dim: int = 32,
        hidden: int = 64,
    ) -> None:
        super().__init__()
        self.parts = layout(n_neighbours)
        self.m = n_neighbours + 1
        self.use_gat, self.use_safety_field, self.use_lstm = use_gat, use_safety_field, use_lstm
        if use_gat:
            self.gat = GraphAttention(NODE_DIM, gat_dim, gat_heads)
            spatial = gat_heads * gat_dim
        else:
            spatial = gat_heads * gat_dim
            self.set_mlp = nn.Sequential(
                nn.Linear(self.m * NODE_DIM, 128), nn.ReLU(), nn.Linear(128, spatial), nn.ELU()
            )
        step_dim = spatial + EGO_DIM + (FIELD_DIM if use_safety_field else 0)
        self.step = nn.Sequential(nn.Linear(step_dim, hidden), nn.ReLU())
        if use_lstm:
            self.lstm = nn.LSTM(hidden, hidden, batch_first=True)
        else:
            self.last = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU())
        self.hidden = hidden
        self.last_attention: torch.Tensor | None = None

    def step_features(self, flat: torch.Tensor) -> torch.Tensor:
        """(..., feature_dim) -> (..., hidden): one decision step's spatial features (any
        leading dimensions: a batch of steps; seeds first, stacked)."""
        p = self.parts
        nodes = flat[..., p["nodes"]].unflatten(-1, (self.m, NODE_DIM))
        if self.use_gat:
            out, attn = self.gat(nodes, flat[..., p["mask"]], queries=1)
            spatial = out[..., 0, :]  # the ego node's aggregate
            self.last_attention = attn.detach()
        else:
            spatial = self.set_mlp(nodes.flatten(-2))
        parts = [spatial, flat[..., p["ego"]]]
        if self.use_safety_field:
            parts.append(flat[..., p["field"]])
        return self.step(torch.cat(parts, dim=-1))

    def forward(self, seq: torch.Tensor) -> torch.Tensor:
        """(..., T, feature_dim) -> (..., hidden)."""
        if not self.use_lstm:
            return self.last(self.step_features(seq[..., -1, :]))
        return self.temporal(self.step_features(seq))

    def temporal(self, steps: torch.Tensor) -> torch.Tensor:
        """(..., T, hidden) step features -> (..., hidden): the LSTM's last output."""
        return lstm_last_output(self.lstm, steps)

    def forward_shifted(
        self, seq: torch.Tensor, next_seq: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(encoding of ``seq``, encoding of ``next_seq`` without gradient) for a batch of
        transitions whose next history is the history shifted by one decision
        (``next_seq[..., :-1, :] == seq[..., 1:, :]``, as :func:`history_sequence` builds
        them).

        The step features of the shared frames are computed once: ``next_seq`` needs only
        those of its newest frame. Each frame's features are computed row by row, so the
        result equals ``forward(seq), forward(next_seq)``; where the frames are not shared
        (or there is no LSTM to read them), it is exactly that.
        """
        t = seq.shape[-2]
        shared = t >= 2 and torch.equal(next_seq[..., :-1, :], seq[..., 1:, :])
        if not self.use_lstm or not shared:
            z = self(seq)
            with torch.no_grad():
                return z, self(next_seq)
        steps = self.step_features(seq)
        z = self.temporal(steps)
        with torch.no_grad():
            newest = self.step_features(next_seq[..., -1, :])
            next_steps = torch.cat([steps[..., 1:, :].detach(), newest.unsqueeze(-2)], dim=-2)
            return z, self.temporal(next_steps)
