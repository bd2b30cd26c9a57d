"""S networks of one architecture as one: every weight with a leading seed dimension.

A learner's network code is written for any leading dimensions (``...``); built from
``nn.Linear`` and ``nn.LSTM`` it is one seed's network, and :func:`stack_modules` turns
S such networks into one whose layers hold the S weights stacked
(:class:`SeedLinear`, :class:`SeedLSTM`), so that the same code runs all S seeds in one
pass on inputs of shape (S, ...): one batched product per layer instead of S small
ones. The seeds stay independent: no product mixes two seeds' weights or inputs, so
each seed's outputs and gradients are its own network's (up to float rounding: a
batched product sums in another order than a single one). ``state_dict`` keys are those
of the single network, each tensor the S seeds' stacked along dimension 0, so
:func:`seed_state` gives any seed's state back in the single network's format.

Why not ``torch.func.vmap``: on this CPU its batched products of these small layers ran
no faster than the S networks one by one (``docs/scaling.md``), and ``nn.LSTM`` has no
batching rule (vmap falls back to a loop over the seeds).
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class SeedLinear(nn.Module):
    """S linear layers: (S, ..., in) -> (S, ..., out), weight (S, out, in)."""

    def __init__(self, seeds: int, in_features: int, out_features: int, bias: bool = True):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        self.weight = nn.Parameter(torch.empty(seeds, out_features, in_features))
        self.bias = nn.Parameter(torch.empty(seeds, out_features)) if bias else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x.shape[0]
        out = _SeedAffine.apply(x.reshape(s, -1, self.in_features), self.weight, self.bias)
        return out.view(*x.shape[:-1], self.out_features)


class _SeedAffine(torch.autograd.Function):
    """(S, N, in) @ weights (S, out, in)^T + bias (S, out), each seed's own product.

    Autograd's gradient of the product comes out as (S, in, out) and is then copied
    transposed into the weight's layout, a strided copy that cost as much as the
    product; here the weight gradient is computed in its own layout (grad^T @ x)."""

    @staticmethod
    def forward(ctx, x, weight, bias):  # type: ignore[override]
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        if bias is None:
            return torch.bmm(x, weight.transpose(1, 2))
        return torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        x, weight = ctx.saved_tensors
        grad_x = torch.bmm(grad, weight) if ctx.needs_input_grad[0] else None
        grad_w = torch.bmm(grad.transpose(1, 2), x) if ctx.needs_input_grad[1] else None
        grad_b = grad.sum(1) if ctx.has_bias and ctx.needs_input_grad[2] else None
        return grad_x, grad_w, grad_b


class SeedLSTM(nn.Module):
    """S one-layer, batch-first LSTMs, ``nn.LSTM``'s parameter names; what reads it is
    :func:`rampbench.features.lstm.lstm_last_output` (the last output from a zero state,
    the one use of an LSTM here), (S, ..., T, in) -> (S, ..., hidden)."""

    def __init__(self, seeds: int, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        h4 = 4 * hidden_size
        self.weight_ih_l0 = nn.Parameter(torch.empty(seeds, h4, input_size))
        self.weight_hh_l0 = nn.Parameter(torch.empty(seeds, h4, hidden_size))
        self.bias_ih_l0 = nn.Parameter(torch.empty(seeds, h4))
        self.bias_hh_l0 = nn.Parameter(torch.empty(seeds, h4))


def stack_modules(modules: list[nn.Module]) -> nn.Module:
    """One network holding ``modules`` (S copies of one architecture) as its seeds:
    each ``nn.Linear`` a :class:`SeedLinear`, each ``nn.LSTM`` a :class:`SeedLSTM`, every
    other parameter stacked in place; the S networks' current weights, in order."""
    stacked = copy.deepcopy(modules[0])
    _stack_into(stacked, modules)
    return stacked


def _stack_into(target: nn.Module, sources: list[nn.Module]) -> None:
    s = len(sources)
    for name, child in list(target.named_children()):
        parts = [getattr(m, name) for m in sources]
        layer: nn.Module
        if isinstance(child, nn.Linear):
            layer = SeedLinear(s, child.in_features, child.out_features, child.bias is not None)
        elif isinstance(child, nn.LSTM):
            if child.num_layers != 1 or not child.batch_first or child.bidirectional:
                raise ValueError("stack_modules: one-layer, batch-first LSTMs only")
            layer = SeedLSTM(s, child.input_size, child.hidden_size)
        else:
            _stack_into(child, parts)
            continue
        layer.to(next(child.parameters()).dtype)
        with torch.no_grad():
            for key, value in layer.named_parameters():
                value.copy_(torch.stack([dict(p.named_parameters())[key] for p in parts]))
        setattr(target, name, layer)
    for key, value in list(target.named_parameters(recurse=False)):
        stacked = torch.stack([dict(m.named_parameters(recurse=False))[key] for m in sources])
        setattr(target, key, nn.Parameter(stacked.detach().clone(), value.requires_grad))


def seed_state(stacked: nn.Module, seed: int) -> dict[str, torch.Tensor]:
    """The ``state_dict`` of seed ``seed``'s network (the single network's keys)."""
    return {k: v[seed].clone() for k, v in stacked.state_dict().items()}


def seed_view(param: torch.Tensor, like: torch.Tensor, single_dims: int) -> torch.Tensor:
    """A parameter of ``single_dims`` dimensions in one seed's network (its own shape) or
    stacked (S, ...), viewed to broadcast against ``like``, whose leading dimension is
    the seed's when the parameter is stacked."""
    if param.dim() == single_dims:
        return param
    extra = like.dim() - param.dim()
    return param.view(param.shape[0], *([1] * extra), *param.shape[1:])


def per_seed_norms(grads: list[torch.Tensor]) -> torch.Tensor:
    """(S,) the 2-norm of each seed's whole gradient (stacked tensors, seed first), as
    ``clip_grad_norm_`` takes it over one network's parameters."""
    norms = torch.stack([g.reshape(g.shape[0], -1).norm(dim=1) for g in grads])
    return norms.norm(dim=0)


class SeedAdam:
    """Adam over stacked parameters, each seed its own optimizer: its own step count
    (bias corrections) and moments, stepping only where ``active``. The update is
    torch's fused Adam kernel (no weight decay, no amsgrad) — the kernel of a single
    seed's optimizer (``rampbench.agents.common.adam``) — called once for every active
    seed's slices of every parameter, each slice with its seed's step count."""

    def __init__(self, params: list[nn.Parameter], lr: float, seeds: int,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:  # fmt: skip
        self.params, self.lr, self.betas, self.eps = params, lr, betas, eps
        self.steps = torch.zeros(seeds, dtype=torch.float32)
        self.exp_avg = [torch.zeros_like(p) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self, active: torch.Tensor | None = None) -> None:
        seeds = range(len(self.steps)) if active is None else active.nonzero().flatten().tolist()
        params, grads, avgs, squares, steps = [], [], [], [], []
        for k in seeds:
            self.steps[k] += 1.0
            for p, m, v in zip(self.params, self.exp_avg, self.exp_avg_sq, strict=True):
                if p.grad is None:
                    continue
                params.append(p.data[k])
                grads.append(p.grad[k])
                avgs.append(m[k])
                squares.append(v[k])
                steps.append(self.steps[k])  # the seed's count, read by the kernel
        if params:
            b1, b2 = self.betas
            torch._fused_adam_(params, grads, avgs, squares, [], steps, amsgrad=False,
                               lr=self.lr, beta1=b1, beta2=b2, weight_decay=0.0,
                               eps=self.eps, maximize=False)  # fmt: skip

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    # -- one seed's state in torch.optim.Adam's format ---------------------------------
    def seed_state_dict(self, seed: int, template: dict) -> dict:
        """Seed ``seed``'s moments and step as ``torch.optim.Adam.state_dict()`` of its
        single network (``template``: that optimizer's state_dict, for the groups)."""
        state = {
            i: {"step": torch.tensor(float(self.steps[seed])),
                "exp_avg": m[seed].clone(), "exp_avg_sq": v[seed].clone()}
            for i, (m, v) in enumerate(zip(self.exp_avg, self.exp_avg_sq, strict=True))
        }  # fmt: skip
        if float(self.steps[seed]) == 0.0:
            state = {}
        return {"state": state, "param_groups": copy.deepcopy(template["param_groups"])}

    def load_seed_state(self, seed: int, state_dict: dict) -> None:
        state = state_dict["state"]
        for i, (m, v) in enumerate(zip(self.exp_avg, self.exp_avg_sq, strict=True)):
            if i in state:
                m[seed].copy_(state[i]["exp_avg"])
                v[seed].copy_(state[i]["exp_avg_sq"])
                self.steps[seed] = float(state[i]["step"])
            else:
                m[seed].zero_(), v[seed].zero_()
                self.steps[seed] = 0.0
