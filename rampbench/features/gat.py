"""Dense multi-head graph attention (Veličković et al. 2018) over ego + neighbours."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class GraphAttention(nn.Module):
    """One GAT layer on a fully connected graph of up to M nodes, with a node mask.

    ``e_ij = LeakyReLU(a_src · W h_i + a_dst · W h_j)``, softmax over the valid ``j`` of
    each ``i`` (padded nodes get no attention), heads concatenated and passed through ELU.
    """

    def __init__(self, in_dim: int, out_dim: int, heads: int = 2, slope: float = 0.2) -> None:
        super().__init__()
        self.heads, self.out_dim = heads, out_dim
        self.proj = nn.Linear(in_dim, heads * out_dim, bias=False)
        self.a_src = nn.Parameter(torch.empty(heads, out_dim))
        self.a_dst = nn.Parameter(torch.empty(heads, out_dim))
        nn.init.xavier_uniform_(self.a_src)
        nn.init.xavier_uniform_(self.a_dst)
        self.slope = slope

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor, queries: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, M, in_dim), mask (B, M) -> (out (B, Q, heads*out_dim), attn (B, heads, Q, M)).

        ``queries``: compute the outputs of the first Q nodes only (all M by default). The
        encoder reads the ego node alone, so it asks for Q = 1: the same ego output for
        1/M of the attention work.
        """
        b, m, _ = x.shape
        q = m if queries is None else queries
        h = self.proj(x).view(b, m, self.heads, self.out_dim)
        src = (h[:, :q] * self.a_src).sum(-1)  # (B, Q, H)
        dst = (h * self.a_dst).sum(-1)  # (B, M, H)
        e = F.leaky_relu(src.permute(0, 2, 1)[..., :, None] + dst.permute(0, 2, 1)[..., None, :],
                         self.slope)  # fmt: skip
        valid = mask[:, None, None, :] > 0.5  # (B, 1, 1, M): attend to valid nodes only
        e = e.masked_fill(~valid, float("-inf"))
        attn = torch.softmax(e, dim=-1)
        attn = torch.nan_to_num(attn, nan=0.0)  # rows of padded nodes: nothing to attend to
        out = torch.einsum("bhij,bjhd->bihd", attn, h).reshape(b, q, self.heads * self.out_dim)
        return F.elu(out), attn
