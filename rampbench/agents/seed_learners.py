"""What every seed-batched learner shares (``rampbench.seed_batch``; ``docs/scaling.md``,
"Seed batches"): S learners of one method and configuration, their networks stacked
(:mod:`rampbench.features.stacked`) and each optimizer a :class:`SeedAdam` holding the S
seeds' own moments and step counts.

A method's batched learner subclasses :class:`SeedLearners`, names the networks it
stacks (``MODULES``) and its optimizers (``OPTIMIZERS``), and writes ``learn(due)``: its
update rule once for every seed in ``due``, on the stacked networks, with each seed's
own sample. Everything else — replay and priorities, exploration, histories, random
streams, counters — stays each learner's own. Each learner's networks are views of its
seed's stacked weights (:func:`share_seed`), so it acts on what the batch has learned;
:meth:`SeedLearners.sync` writes a seed's optimizer state back into its learner, which
then validates, saves and checkpoints as a single-seed learner does.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from rampbench.features.stacked import SeedAdam, per_seed_norms, stack_modules


class SeedLearners:
    """S learners of one configuration, learning together."""

    # the learner attributes stacked (online networks and their targets)
    MODULES: ClassVar[tuple[str, ...]] = ()
    # optimizer attribute -> the modules whose parameters it steps, in its own order
    OPTIMIZERS: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __init__(self, agents: list[Any]) -> None:
        """``agents``: one learner per slot, None for an idle slot (a seed already done:
        its slot holds a copy of another seed's weights, computed on and never read)."""
        self.agents = list(agents)
        self.seeds = len(agents)
        template = next(a for a in agents if a is not None)
        self.config: dict = template.config  # one configuration for every seed
        for name in self.MODULES:
            stacked = stack_modules([getattr(a or template, name) for a in agents])
            setattr(self, name, stacked)
            for k, agent in enumerate(agents):
                if agent is not None:
                    share_seed(getattr(agent, name), stacked, k)
        self.optimizers: dict[str, SeedAdam] = {}
        for opt, modules in self.OPTIMIZERS.items():
            params = [p for m in modules for p in getattr(self, m).parameters()]
            lr = getattr(template, opt).param_groups[0]["lr"]
            seed_adam = SeedAdam(params, lr, self.seeds)
            for k, agent in enumerate(agents):
                if agent is not None:
                    seed_adam.load_seed_state(k, getattr(agent, opt).state_dict())
            self.optimizers[opt] = seed_adam

    def leave(self, slots: list[int]) -> None:
        """The seeds in ``slots`` are done (trained, or stopped): their slots go idle."""
        for k in slots:
            self.agents[k] = None

    def act(self, observations: list[dict | None], deterministic: bool = False) -> list[Any]:
        """Each learner's action on its observation, None for an idle slot (None
        observation); each acting alone (a method whose acting is worth batching
        overrides this)."""
        pairs = zip(self.agents, observations, strict=True)
        return [None if o is None else a.act(o, deterministic) for a, o in pairs]

    def learn(self, due: list[int]) -> dict[int, dict]:
        """One update of each learner in ``due`` (the others' weights stay); per seed,
        its statistics, or ``{"error": ...}`` where a loss was not finite (that seed
        must stop; its weights are not stepped)."""
        raise NotImplementedError

    def sync(self, k: int) -> None:
        """Seed ``k``'s learner gets its optimizer states (its weights are the batch's
        already: :func:`share_seed`)."""
        agent = self.agents[k]
        for opt, seed_adam in self.optimizers.items():
            single = getattr(agent, opt)
            single.load_state_dict(seed_adam.seed_state_dict(k, single.state_dict()))

    # -- helpers of learn ------------------------------------------------------------
    def active(self, due: list[int]) -> torch.Tensor:
        """(S,) True for the seeds in ``due``."""
        mask = torch.zeros(self.seeds, dtype=torch.bool)
        mask[due] = True
        return mask

    def sample(self, replay: str, due: list[int], batch_size: int,
               beta: bool = False) -> tuple[list, dict[str, torch.Tensor]]:  # fmt: skip
        """Each due seed's sample from its buffer ``replay`` (at its own β when
        ``beta``), stacked to (S, B, ...) tensors with their importance weights under
        ``"weights"``; a seed not due gets a copy of a due seed's sample (computed on,
        never stepped, and drawing nothing from its own streams). Also the per-seed
        samples (None where not due), for their indices."""
        samples: list[tuple | None] = [None] * self.seeds
        for k in due:
            agent = self.agents[k]
            buffer = getattr(agent, replay)
            samples[k] = buffer.sample(batch_size, *([agent.beta] if beta else []))
        filler = next(x for x in samples if x is not None)
        rows = [x or filler for x in samples]
        batch = {key: torch.from_numpy(np.stack([x[2][key] for x in rows])) for key in filler[2]}
        batch["weights"] = torch.from_numpy(np.stack([x[1] for x in rows]).astype(np.float32))
        return samples, batch

    def step(self, opt: str, loss: torch.Tensor, active: torch.Tensor,
             clip: float | None = None) -> None:  # fmt: skip
        """Backward of the active seeds' (S,) ``loss`` and optimizer ``opt``'s step for
        them, each seed's gradient clipped to norm ``clip`` over that optimizer's
        parameters first (as ``clip_grad_norm_`` clips one network's)."""
        seed_adam = self.optimizers[opt]
        seed_adam.zero_grad()
        torch.where(active, loss, torch.zeros_like(loss)).sum().backward()
        if clip is not None:
            clip_grad_norms_(seed_adam.params, clip)
        seed_adam.step(active)


def share_seed(single: nn.Module, stacked: nn.Module, k: int) -> None:
    """Make ``single``'s parameters views of seed ``k``'s weights in ``stacked``: what the
    batch learns, the learner acts on at once (its acting, its greedy values in
    ``remember``, its validation, policy files and checkpoints read its own modules),
    with no copy."""
    weights = dict(stacked.named_parameters())
    for name, p in single.named_parameters():
        p.data = weights[name].data[k]


def clip_grad_norms_(params: list[nn.Parameter], max_norm: float) -> None:
    """``clip_grad_norm_`` for each seed of stacked parameters: seed k's gradients
    scaled by min(1, max_norm / (its norm + 1e-6)), as torch scales one network's."""
    grads = [p.grad for p in params if p.grad is not None]
    coef = (max_norm / (per_seed_norms(grads) + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(-1, *([1] * (g.dim() - 1))))


@torch.no_grad()
def copy_seeds_(target: nn.Module, source: nn.Module, active: torch.Tensor) -> None:
    """The hard target update of the active seeds: their target weights <- online."""
    targets, sources = _seed_views(target, source, active)
    torch._foreach_copy_(targets, sources)


@torch.no_grad()
def soft_update_seeds_(target: nn.Module, source: nn.Module, tau: float,
                       active: torch.Tensor) -> None:  # fmt: skip
    """Polyak averaging of the active seeds' targets, the operations of
    :func:`rampbench.agents.common.soft_update` on their slices in place (so a seed's
    values are its own, and an idle seed's weights are not read or written)."""
    targets, sources = _seed_views(target, source, active)
    torch._foreach_mul_(targets, 1.0 - tau)
    torch._foreach_add_(targets, sources, alpha=tau)


def _seed_views(target: nn.Module, source: nn.Module,
                active: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:  # fmt: skip
    """The active seeds' slices of every stacked parameter of ``target`` and ``source``."""
    seeds = active.nonzero().flatten().tolist()
    pairs = list(zip(target.parameters(), source.parameters(), strict=True))
    return [t[k] for t, _ in pairs for k in seeds], [s[k] for _, s in pairs for k in seeds]


def seed_floats(values: torch.Tensor) -> list[float]:
    """(S,) tensor -> per-seed floats."""
    return [float(v) for v in values.detach()]
