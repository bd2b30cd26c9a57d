"""Dense multi-head graph attention over ego + neighbours, GATv2 scoring (Brody, Alon &
Yahav, ICLR 2022).

The textbook GAT score ``LeakyReLU(a_src · W h_i + a_dst · W h_j)`` is monotone in the
neighbour's projection alone: every query ranks the neighbours the same way (its
"static attention"), so the ego cannot pick out, say, the target-lane leader by what it
is *relative to the ego*. GATv2 scores the pair, ``e_ij = a · LeakyReLU(W_q h_i + W_k
h_j)``, which can; the paper's attention "emphasizes key neighbors based on position,
distance, and velocity", and the node features are already ego-relative.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from rampbench.features.attention_kernel import EgoAttention
from rampbench.features.stacked import seed_view


class GraphAttention(nn.Module):
    """One GATv2 layer on a fully connected graph of up to M nodes, with a node mask.

    ``e_ij = a · LeakyReLU(W_q h_i + W_k h_j)`` per head, softmax over the valid ``j``
    of each ``i`` (padded nodes get no attention), ``out_i = ELU(Σ_j α_ij W_k h_j)``,
    heads concatenated.
    """

    def __init__(self, in_dim: int, out_dim: int, heads: int = 2, slope: float = 0.2) -> None:
        super().__init__()
        self.heads, self.out_dim = heads, out_dim
        self.query = nn.Linear(in_dim, heads * out_dim, bias=False)
        self.key = nn.Linear(in_dim, heads * out_dim, bias=True)
        self.attend = nn.Parameter(torch.empty(heads, out_dim))
        nn.init.xavier_uniform_(self.attend)
        self.slope = slope

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor, queries: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """x (..., M, in_dim), mask (..., M) -> (out (..., Q, heads*out_dim), attn (...,
        heads, Q, M)); any leading dimensions (a batch; seeds first, stacked:
        ``rampbench.features.stacked``).

        ``queries``: compute the outputs of the first Q nodes only (all M by default). The
        encoder reads the ego node alone, so it asks for Q = 1.
        """
        *lead, m, _ = x.shape
        q = m if queries is None else queries
        h, d = self.heads, self.out_dim
        if q == 1 and x.dtype == torch.float32:
            return self._ego(x, mask)
        # The pair tensor (the layer's largest) is built node-major, (..., Q, M, H, D), so
        # that no operand needs a transposed copy; only the scores turn head-major.
        keys = self.key(x).view(*lead, m, h, d)  # (..., M, H, D)
        qs = self.query(x[..., :q, :]).view(*lead, q, h, d)  # (..., Q, H, D)
        pair = F.leaky_relu(qs.unsqueeze(-3) + keys.unsqueeze(-4), self.slope)  # (..., Q, M, H, D)
        attend = seed_view(self.attend, pair, 2)
        e = (pair * attend).sum(-1).movedim(-1, -3)  # (..., H, Q, M)
        valid = mask[..., None, None, :] > 0.5  # attend to valid nodes only
        e = e.masked_fill(~valid, float("-inf"))
        attn = torch.softmax(e, dim=-1)
        attn = torch.nan_to_num(attn, nan=0.0)  # rows of padded nodes: nothing to attend to
        out = attn @ keys.transpose(-3, -2)  # (..., H, Q, D)
        return F.elu(out.transpose(-3, -2).reshape(*lead, q, h * d)), attn

    def _ego(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward` for the ego's query alone, in one compiled pass
        (:mod:`rampbench.features.attention_kernel`): the same values, no pair tensor."""
        *lead, m, _ = x.shape
        h, d = self.heads, self.out_dim
        rows = x[..., 0, :].numel() // x.shape[-1]
        keys = self.key(x).reshape(rows, m, h, d)
        qs = self.query(x[..., :1, :]).reshape(rows, h, d)
        attend = self.attend if self.attend.dim() == 3 else self.attend.unsqueeze(0)
        out, attn = EgoAttention.apply(qs, keys, attend, mask.reshape(rows, m).float(), self.slope)
        return F.elu(out.view(*lead, 1, h * d)), attn.view(*lead, h, 1, m)
