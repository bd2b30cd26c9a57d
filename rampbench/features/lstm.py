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

The same function serves S seeds' LSTMs stacked (:class:`rampbench.features.stacked.
SeedLSTM`, a seed batch): every product is then a batched one over the seeds, and a
single network is the batch of one. PER-HRL's encoder (64 units over 4 decisions) reads
its LSTM here too, so a seed computes alike alone and batched. The parameters stay
those of an ``nn.LSTM`` (its initialisation, its ``state_dict`` keys), so a module keeps
its policy files and seeds. The value equals ``nn.LSTM``'s up to float rounding (the
products are summed in another order); ``tests/test_lstm.py`` checks values and
gradients against it, for one network and for stacked seeds. Described in
``docs/scaling.md`` ("Learning"), measured in ``results/bench.md`` (the training loop).
"""

from __future__ import annotations

import torch
from torch import nn

from rampbench.features.stacked import SeedLSTM


class _LastOutput(torch.autograd.Function):
    """(S, B, T, in) sequences -> (S, B, H) last hidden states of S one-layer LSTMs
    (weights (S, 4H, in), (S, 4H, H), biases (S, 4H)), zero start.

    Gate order is torch's: input, forget, cell, output."""

    @staticmethod
    def forward(ctx, seq, w_ih, w_hh, b_ih, b_hh):  # type: ignore[override]
        s, b, t, n_in = seq.shape
        h4 = w_ih.shape[1]
        hid = h4 // 4
        steps = seq.transpose(1, 2).reshape(s, t * b, n_in)  # time-major rows per seed
        bias = (b_ih + b_hh).unsqueeze(1)
        projected = torch.baddbmm(bias, steps, w_ih.transpose(1, 2)).view(s, t, b, h4)
        gates = torch.empty_like(projected)  # activated gates, per step
        cells = torch.empty(s, t, b, hid, dtype=seq.dtype)
        tanh_cells = torch.empty_like(cells)  # kept for backward
        outputs = torch.empty(s, t, b, hid, dtype=seq.dtype)  # h_t
        w_hh_t = w_hh.transpose(1, 2)
        for k in range(t):
            z = projected[:, k]
            if k > 0:
                z = torch.baddbmm(z, outputs[:, k - 1], w_hh_t)
            a = gates[:, k]
            torch.sigmoid(z, out=a)
            torch.tanh(z[..., 2 * hid : 3 * hid], out=a[..., 2 * hid : 3 * hid])
            i, f, g = a[..., :hid], a[..., hid : 2 * hid], a[..., 2 * hid : 3 * hid]
            if k == 0:
                torch.mul(i, g, out=cells[:, k])
            else:
                torch.addcmul(i * g, f, cells[:, k - 1], out=cells[:, k])
            torch.tanh(cells[:, k], out=tanh_cells[:, k])
            torch.mul(a[..., 3 * hid :], tanh_cells[:, k], out=outputs[:, k])
        ctx.save_for_backward(steps, w_ih, w_hh, gates, cells, tanh_cells, outputs)
        ctx.shape = (s, b, t, n_in)
        return outputs[:, t - 1].clone()

    @staticmethod
    def backward(ctx, grad_h):  # type: ignore[override]
        steps, w_ih, w_hh, gates, cells, tanh_cells, outputs = ctx.saved_tensors
        s, b, t, n_in = ctx.shape
        hid = w_hh.shape[2]
        grad_z = torch.empty_like(gates)  # dL/d(pre-activation gates), per step
        dh = grad_h
        dc = None
        for k in range(t - 1, -1, -1):
            a = gates[:, k]
            i, f, g, o = (
                a[..., :hid],
                a[..., hid : 2 * hid],
                a[..., 2 * hid : 3 * hid],
                a[..., 3 * hid :],
            )
            tanh_c = tanh_cells[:, k]
            dc_k = dh * o * (1.0 - tanh_c * tanh_c)
            dc = dc_k if dc is None else dc + dc_k
            dz = grad_z[:, k]
            torch.mul(dc * g, i * (1.0 - i), out=dz[..., :hid])
            if k > 0:
                torch.mul(dc * cells[:, k - 1], f * (1.0 - f), out=dz[..., hid : 2 * hid])
            else:
                dz[..., hid : 2 * hid].zero_()  # the cell before the first step is zero
            torch.mul(dc * i, 1.0 - g * g, out=dz[..., 2 * hid : 3 * hid])
            torch.mul(dh * tanh_c, o * (1.0 - o), out=dz[..., 3 * hid :])
            if k > 0:
                dh = torch.bmm(dz, w_hh)
                dc = dc * f
        flat = grad_z.view(s, t * b, 4 * hid)
        grad_w_ih = flat.transpose(1, 2) @ steps
        recurrent = grad_z[:, 1:].reshape(s, (t - 1) * b, 4 * hid)
        grad_w_hh = recurrent.transpose(1, 2) @ outputs[:, :-1].reshape(s, (t - 1) * b, hid)
        grad_b = flat.sum(1)
        grad_seq = None
        if ctx.needs_input_grad[0]:
            grad_seq = (flat @ w_ih).view(s, t, b, n_in).transpose(1, 2)
        return grad_seq, grad_w_ih, grad_w_hh, grad_b, grad_b.clone()


def lstm_last_output(lstm: nn.LSTM | SeedLSTM, seq: torch.Tensor) -> torch.Tensor:
    """``lstm(seq)[0][..., -1, :]`` for a one-layer, batch-first ``nn.LSTM`` from a zero
    state, (..., T, in) -> (..., hidden); for S seeds' LSTMs stacked
    (:class:`SeedLSTM`), (S, ..., T, in) -> (S, ..., hidden)."""
    if isinstance(lstm, SeedLSTM):
        s, *lead, t, n_in = seq.shape
        last = _LastOutput.apply(seq.reshape(s, -1, t, n_in), *_weights(lstm))
        return last.view(s, *lead, -1)
    if lstm.num_layers != 1 or not lstm.batch_first or lstm.bidirectional or not lstm.bias:
        raise ValueError("lstm_last_output: a one-layer, batch-first LSTM with biases")
    *lead, t, n_in = seq.shape
    if lstm.proj_size:
        raise ValueError("lstm_last_output: no projection")
    if not (torch.is_grad_enabled() and (seq.requires_grad or lstm.weight_ih_l0.requires_grad)):
        # no gradient due (a decision's greedy values, a target): torch's kernel is one
        # call, where the written-out steps are some fifty small ones
        return lstm(seq.reshape(-1, t, n_in))[0][:, -1].view(*lead, -1)
    one = [p.unsqueeze(0) for p in _weights(lstm)]  # a single network: the batch of one seed
    return _LastOutput.apply(seq.reshape(1, -1, t, n_in), *one).view(*lead, -1)


def _weights(lstm: nn.LSTM | SeedLSTM) -> list[torch.Tensor]:
    names = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")
    return [getattr(lstm, name) for name in names]
