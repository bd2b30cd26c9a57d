"""An LSTM's last output, forward and backward written out for short histories.

A method that reads only the last output of a one-layer LSTM over a few decisions from a
zero state (Robust-HRL: 3 steps, width 256, batch 64) spends most of a learning step in
``nn.LSTM``'s general kernel: every step's recurrent product (also the first, of a zero
state), and in the backward pass a separate weight gradient per step, summed. Here the
same function is computed with what it needs:

- the input projection of all steps in one product, the recurrent product from the
  second step on (the state before the first is zero);
- backward, one product for the recurrent weights' gradient over all steps, one for the
  input weights', and no gradient for the state before the first step.

The parameters stay those of an ``nn.LSTM`` (its initialisation, its ``state_dict``
keys), so a module keeps its policy files and seeds. The value equals ``nn.LSTM``'s up to
float rounding (the products are summed in another order); ``tests/test_lstm.py`` checks
values and gradients against it. Described in ``docs/scaling.md`` ("Learning"), measured
in ``results/bench.md`` (the training loop).
"""

from __future__ import annotations

import torch
from torch import nn

from rampbench.features.stacked import SeedLSTM


class _LastOutput(torch.autograd.Function):
    """(B, T, in) sequence -> (B, H) last hidden state of a one-layer LSTM, zero start.

    Gate order is torch's: input, forget, cell, output."""

    @staticmethod
    def forward(ctx, seq, w_ih, w_hh, b_ih, b_hh):  # type: ignore[override]
        b, t, n_in = seq.shape
        h4 = w_ih.shape[0]
        hid = h4 // 4
        steps = seq.transpose(0, 1).reshape(t * b, n_in)  # time-major rows
        projected = torch.addmm(b_ih + b_hh, steps, w_ih.t()).view(t, b, h4)
        gates = torch.empty_like(projected)  # activated gates, per step
        cells = torch.empty(t, b, hid, dtype=seq.dtype)
        tanh_cells = torch.empty_like(cells)  # kept for backward
        outputs = torch.empty(t, b, hid, dtype=seq.dtype)  # h_t
        for k in range(t):
            z = projected[k] if k == 0 else torch.addmm(projected[k], outputs[k - 1], w_hh.t())
            a = gates[k]
            torch.sigmoid(z, out=a)
            torch.tanh(z[:, 2 * hid : 3 * hid], out=a[:, 2 * hid : 3 * hid])
            i, f, g, o = a[:, :hid], a[:, hid : 2 * hid], a[:, 2 * hid : 3 * hid], a[:, 3 * hid :]
            if k == 0:
                torch.mul(i, g, out=cells[k])
            else:
                torch.addcmul(i * g, f, cells[k - 1], out=cells[k])
            torch.tanh(cells[k], out=tanh_cells[k])
            torch.mul(o, tanh_cells[k], out=outputs[k])
        ctx.save_for_backward(steps, w_ih, w_hh, gates, cells, tanh_cells, outputs)
        ctx.shape = (b, t, n_in)
        return outputs[t - 1].clone()

    @staticmethod
    def backward(ctx, grad_h):  # type: ignore[override]
        steps, w_ih, w_hh, gates, cells, tanh_cells, outputs = ctx.saved_tensors
        b, t, n_in = ctx.shape
        hid = w_hh.shape[1]
        grad_z = torch.empty_like(gates)  # dL/d(pre-activation gates), per step
        dh = grad_h
        dc = None
        for k in range(t - 1, -1, -1):
            a = gates[k]
            i, f, g, o = a[:, :hid], a[:, hid : 2 * hid], a[:, 2 * hid : 3 * hid], a[:, 3 * hid :]
            tanh_c = tanh_cells[k]
            dc_k = dh * o * (1.0 - tanh_c * tanh_c)
            dc = dc_k if dc is None else dc + dc_k
            dz = grad_z[k]
            torch.mul(dc * g, i * (1.0 - i), out=dz[:, :hid])
            if k > 0:
                torch.mul(dc * cells[k - 1], f * (1.0 - f), out=dz[:, hid : 2 * hid])
            else:
                dz[:, hid : 2 * hid].zero_()  # the cell before the first step is zero
            torch.mul(dc * i, 1.0 - g * g, out=dz[:, 2 * hid : 3 * hid])
            torch.mul(dh * tanh_c, o * (1.0 - o), out=dz[:, 3 * hid :])
            if k > 0:
                dh = dz @ w_hh
                dc = dc * f
        flat = grad_z.view(t * b, 4 * hid)
        grad_w_ih = flat.t() @ steps
        grad_w_hh = grad_z[1:].view((t - 1) * b, 4 * hid).t() @ outputs[:-1].reshape(-1, hid)
        grad_b = flat.sum(0)
        grad_seq = None
        if ctx.needs_input_grad[0]:
            grad_seq = (flat @ w_ih).view(t, b, n_in).transpose(0, 1)
        return grad_seq, grad_w_ih, grad_w_hh, grad_b, grad_b.clone()


def lstm_last_output(lstm: nn.LSTM | SeedLSTM, seq: torch.Tensor) -> torch.Tensor:
    """``lstm(seq)[0][:, -1]`` for a one-layer, batch-first ``nn.LSTM`` from a zero
    state; (B, T, in) -> (B, hidden)."""
    if isinstance(lstm, SeedLSTM):  # S seeds stacked: (S, B, T, in) -> (S, B, hidden)
        return lstm(seq)[0][..., -1, :]
    if lstm.num_layers != 1 or not lstm.batch_first or lstm.bidirectional or not lstm.bias:
        raise ValueError("lstm_last_output: a one-layer, batch-first LSTM with biases")
    if lstm.proj_size:
        raise ValueError("lstm_last_output: no projection")
    return _LastOutput.apply(
        seq, lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0
    )
