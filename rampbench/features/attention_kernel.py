"""The ego's GATv2 attention (:class:`rampbench.features.gat.GraphAttention` with one
query) as one compiled pass forward and one backward.

Written in torch, the layer builds its pair tensor ``LeakyReLU(W_q h_0 + W_k h_j)`` of
shape (..., M, H, D) — as large as the keys themselves — and reads or writes it some
ten times per update: the sum, the activation, the product with ``a``, the reduction,
each one's gradient, and a transposed copy of the keys for the weighted sum. In a
PER-HRL update of a seed batch that was most of the time (``docs/scaling.md``,
"Learning"). Here each row (one decision step of one sample) is scored, softmaxed and
aggregated in one loop, so the pair tensor is never stored; backward recomputes the
activation from the keys.

Each row's arithmetic is the same whichever batch holds it (a row never reads another
row), so a seed computes alike alone and in a seed batch. The values equal the torch
form's up to float rounding (sums in another order); ``tests/test_features.py`` checks
values and gradients against it.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

# Sums may be reordered (so the loops over D vectorize); NaN and inf keep their meaning,
# so a diverged network's loss stays non-finite and the run stops as any other does.
_FAST = {"reassoc", "contract"}


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _forward(q, k, a, mask, slope, rows_per_seed):  # pragma: no cover - compiled
    """q (R, H, D) ego queries, k (R, M, H, D) keys, a (S, H, D) attention vectors (row
    r is seed r // rows_per_seed's), mask (R, M) -> (out (R, H, D), attn (R, H, M))."""
    rows, m_nodes, heads, dim = k.shape
    attn = np.zeros((rows, heads, m_nodes), np.float32)
    out = np.zeros((rows, heads, dim), np.float32)
    score = np.empty(m_nodes, np.float32)
    for r in range(rows):
        s = r // rows_per_seed
        for h in range(heads):
            top = -np.inf
            valid = 0
            for m in range(m_nodes):
                if mask[r, m] > 0.5:
                    e = np.float32(0.0)
                    for d in range(dim):
                        x = q[r, h, d] + k[r, m, h, d]
                        e += a[s, h, d] * (x if x > 0 else slope * x)
                    score[m] = e
                    top = max(top, e)
                    valid += 1
            if valid == 0:  # a padded step: nothing to attend to, out 0 (as nan_to_num)
                continue
            total = np.float32(0.0)
            for m in range(m_nodes):
                if mask[r, m] > 0.5:
                    w = np.exp(score[m] - top)
                    attn[r, h, m] = w
                    total += w
            for m in range(m_nodes):
                w = attn[r, h, m] / total
                attn[r, h, m] = w
                if w != 0:
                    for d in range(dim):
                        out[r, h, d] += w * k[r, m, h, d]
    return out, attn


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _backward(grad_out, q, k, a, attn, slope, rows_per_seed):  # pragma: no cover - compiled
    """The gradients (dq, dk, da) of :func:`_forward`'s ``out`` for ``grad_out``."""
    rows, m_nodes, heads, dim = k.shape
    dq = np.zeros((rows, heads, dim), np.float32)
    dk = np.empty((rows, m_nodes, heads, dim), np.float32)
    da = np.zeros(a.shape, np.float32)
    d_attn = np.empty(m_nodes, np.float32)
    for r in range(rows):
        s = r // rows_per_seed
        for h in range(heads):
            # through out = Σ_m α_m k_m, then the softmax: de_m = α_m (dα_m − Σ α dα)
            mean = np.float32(0.0)
            for m in range(m_nodes):
                g = np.float32(0.0)
                for d in range(dim):
                    g += grad_out[r, h, d] * k[r, m, h, d]
                d_attn[m] = g
                mean += attn[r, h, m] * g
            for m in range(m_nodes):
                w = attn[r, h, m]
                de = w * (d_attn[m] - mean)
                for d in range(dim):
                    # through e_m = Σ_d a_d LeakyReLU(q_d + k_md), recomputed
                    x = q[r, h, d] + k[r, m, h, d]
                    if x > 0:
                        dx, act = de * a[s, h, d], x
                    else:
                        dx, act = de * a[s, h, d] * slope, slope * x
                    dk[r, m, h, d] = w * grad_out[r, h, d] + dx
                    dq[r, h, d] += dx
                    da[s, h, d] += de * act
    return dq, dk, da


class EgoAttention(torch.autograd.Function):
    """(q (R, H, D), k (R, M, H, D), a (S, H, D), mask (R, M)) -> (out (R, H, D) before
    the ELU, attention (R, H, M)); float32, rows grouped by seed (R = S x rows per
    seed). The attention is an output without gradient (the encoder keeps it for
    rendering)."""

    @staticmethod
    def forward(ctx, q, k, a, mask, slope):  # type: ignore[override]
        rows_per_seed = q.shape[0] // a.shape[0]
        args = [t.detach().contiguous().numpy() for t in (q, k, a, mask)]
        out, attn = _forward(*args, np.float32(slope), rows_per_seed)
        ctx.arrays, ctx.slope, ctx.rows_per_seed = args, slope, rows_per_seed
        ctx.attn = attn
        result = torch.from_numpy(attn)
        ctx.mark_non_differentiable(result)
        return torch.from_numpy(out), result

    @staticmethod
    def backward(ctx, grad_out, _grad_attn):  # type: ignore[override]
        q, k, a, _ = ctx.arrays
        g = grad_out.contiguous().numpy()
        dq, dk, da = _backward(g, q, k, a, ctx.attn, np.float32(ctx.slope), ctx.rows_per_seed)
        return torch.from_numpy(dq), torch.from_numpy(dk), torch.from_numpy(da), None, None
