"""The written-out LSTM (``rampbench.features.lstm``) against ``nn.LSTM``."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from rampbench.features.lstm import _LastOutput, lstm_last_output


def _lstm(n_in: int, hidden: int, seed: int) -> nn.LSTM:
    torch.manual_seed(seed)
    return nn.LSTM(n_in, hidden, batch_first=True).double()


@pytest.mark.parametrize("steps", [1, 2, 3, 5])
def test_value_and_gradients_equal_nn_lstm(steps):
    """Same last output and the same gradients for every weight, bias and the input
    (float64, so only the summation order differs)."""
    lstm = _lstm(7, 12, steps)
    seq = torch.randn(9, steps, 7, dtype=torch.float64, requires_grad=True)
    reference = lstm(seq)[0][:, -1]
    written = lstm_last_output(lstm, seq)
    torch.testing.assert_close(written, reference, rtol=0, atol=1e-12)
    weights = torch.randn_like(reference)  # a loss that weighs every output differently
    wrt = [seq, *lstm.parameters()]
    expected = torch.autograd.grad((weights * reference).sum(), wrt)
    got = torch.autograd.grad((weights * written).sum(), wrt)
    names = ["input", *(n for n, _ in lstm.named_parameters())]
    for name, g, e in zip(names, got, expected, strict=True):
        torch.testing.assert_close(g, e, rtol=0, atol=1e-12, msg=name)


def test_passes_torchs_gradient_check():
    """Backward against finite differences of forward, for every input of the Function."""
    lstm = _lstm(3, 4, 0)
    seq = torch.randn(2, 2, 3, 3, dtype=torch.float64, requires_grad=True)  # 2 seeds
    params = tuple(torch.stack([p.detach(), p.detach() + 0.1]).requires_grad_(True)
                   for p in lstm.parameters())  # fmt: skip
    assert torch.autograd.gradcheck(_LastOutput.apply, (seq, *params))


def test_float32_close_to_nn_lstm_and_biases_get_own_gradients():
    torch.manual_seed(3)
    lstm = nn.LSTM(15, 256, batch_first=True)
    seq = torch.randn(64, 3, 15)
    torch.testing.assert_close(lstm_last_output(lstm, seq), lstm(seq)[0][:, -1])
    lstm_last_output(lstm, seq).sum().backward()
    assert lstm.bias_ih_l0.grad is not None and lstm.bias_hh_l0.grad is not None
    torch.testing.assert_close(lstm.bias_ih_l0.grad, lstm.bias_hh_l0.grad, rtol=0, atol=0)
    # each bias owns its gradient: clipping or an optimizer scaling one in place must
    # not scale the other
    assert lstm.bias_ih_l0.grad.data_ptr() != lstm.bias_hh_l0.grad.data_ptr()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_layers": 2},
        {"batch_first": False},
        {"bidirectional": True},
        {"bias": False},
        {"proj_size": 2},
    ],  # fmt: skip
)
def test_refuses_lstms_it_does_not_compute(kwargs):
    lstm = nn.LSTM(3, 4, **{"batch_first": True, **kwargs})
    with pytest.raises(ValueError):
        lstm_last_output(lstm, torch.zeros(1, 2, 3))


def test_stacked_seeds_give_each_seeds_own_value_and_gradients():
    """S LSTMs stacked (a seed batch) compute what each computes alone."""
    from rampbench.features.stacked import stack_modules

    class Net(nn.Module):
        def __init__(self, seed: int) -> None:
            super().__init__()
            self.lstm = _lstm(5, 8, seed)

    nets = [Net(seed) for seed in range(3)]
    stacked = stack_modules(nets).lstm
    seq = torch.randn(3, 4, 6, 3, 5, dtype=torch.float64)  # seeds, 4 x 6 sequences of 3
    out = lstm_last_output(stacked, seq)
    assert out.shape == (3, 4, 6, 8)
    weights = torch.randn_like(out)
    grads = torch.autograd.grad((weights * out).sum(), list(stacked.parameters()))
    for k, net in enumerate(nets):
        alone = net.lstm(seq[k].reshape(24, 3, 5))[0][:, -1].view(4, 6, 8)
        torch.testing.assert_close(out[k], alone, rtol=0, atol=1e-12)
        own = torch.autograd.grad((weights[k] * alone).sum(), list(net.lstm.parameters()))
        for g, o in zip(grads, own, strict=True):
            torch.testing.assert_close(g[k], o, rtol=0, atol=1e-12)
