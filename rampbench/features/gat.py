"""Dense multi-head graph attention (Veličković et al. 2018) over ego + neighbours."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class GraphAttention(nn.Module):
    """One GAT layer on a fully connected graph of up to M nodes, with a node mask.

    ``e_ij = LeakyReLU(a_src · W h_i + a_dst · W h_j)``, softmax over the valid ``j`` of
    each ``i`` (padded nodes get no attention), ``out_i = ELU(Σ_j α_ij W h_j)`` with heads
    concatenated.

    The projection is linear without bias, so both sums are computed in the (small)
    input space: ``a · W h = (Wᵀ a) · h`` and ``Σ_j α_ij W h_j = W Σ_j α_ij h_j``. The
    function and its parameters are those of the textbook layer; the work no longer
    scales with M × heads × out_dim (the large tensor of the direct form).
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
        b, m, in_dim = x.shape
        q = m if queries is None else queries
        w = self.proj.weight.view(self.heads, self.out_dim, in_dim)  # W of each head
        # attention vectors pulled back through W: (in_dim, 2 heads), one matmul for both
        pulled = torch.cat([torch.einsum("hdi,hd->ih", w, self.a_src),
                            torch.einsum("hdi,hd->ih", w, self.a_dst)], dim=1)  # fmt: skip
        scores = (x @ pulled).transpose(1, 2)  # (B, 2H, M)
        src, dst = scores[:, : self.heads, :q], scores[:, self.heads :]
        e = F.leaky_relu(src[..., :, None] + dst[..., None, :], self.slope)  # (B, H, Q, M)
        valid = mask[:, None, None, :] > 0.5  # (B, 1, 1, M): attend to valid nodes only
        e = e.masked_fill(~valid, float("-inf"))
        attn = torch.softmax(e, dim=-1)
        attn = torch.nan_to_num(attn, nan=0.0)  # rows of padded nodes: nothing to attend to
        pooled = (attn.reshape(b, self.heads * q, m) @ x).view(b, self.heads, q, in_dim)
        out = torch.einsum("bhqi,hdi->bqhd", pooled, w).reshape(b, q, self.heads * self.out_dim)
        return F.elu(out), attn
