"""PER-HRL (Wang et al.): spatial-temporal encoder + hierarchical double DQN + PER.

Reads top to bottom: the network, acting, learning, state. Choices the paper leaves
open are ours and marked so:

* both levels learn from the same eq.-7 reward (ours; the paper's hybrid reward
  mechanism does not give the split);
* the lower head takes the encoder output and the upper choice (one-hot);
* double-DQN targets: upper ``r + γ Q_u'(s', argmax_u Q_u(s'))``; lower
  ``r + γ Q_l'(s', u*, argmax_l Q_l(s', u*))`` with ``u*`` the online greedy upper
  choice at ``s'`` (ours);
* Huber loss weighted by PER importance weights, Adam, gradient-norm clipping, hard
  target updates; ε linear from ``eps_start`` to ``eps_end`` over ``eps_fraction`` of
  the training episodes; β of PER from ``beta_start`` to 1 over training;
* the history is ``seq_len`` decision steps (2 s at 2 Hz), padded at an episode's start
  with zeros (``history_padding``; ``"first"`` repeats the first frame instead);
* infeasible actions are masked (the scenario's ``action_mask``: no lane change where
  none toward the goal is possible): when acting, greedy and random alike, and in the
  next state's argmax of both targets.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from rampbench.agents.base import Method
from rampbench.agents.common import (
    EXPLORATION,
    TorchStateMixin,
    adam,
    history_sequence,
    linear_epsilon,
    seed_torch,
    upper_mask,
)
from rampbench.agents.replay import ReplayBuffer
from rampbench.agents.seed_learners import SeedLearners, copy_seeds_
from rampbench.control.planner import LANE_CHANGE, LOWER_ACTIONS, UPPER_ACTIONS, decode, encode
from rampbench.features.encoder import Encoder
from rampbench.features.observation import feature_dim, featurize

N_UPPER, N_LOWER = len(UPPER_ACTIONS), len(LOWER_ACTIONS)


class HierarchicalQNet(nn.Module):
    """Encoder -> upper Q over {keep, change}; encoder ⊕ upper choice -> lower Q (3)."""

    def __init__(self, n_neighbours: int, config: dict) -> None:
        super().__init__()
        self.encoder = Encoder(
            n_neighbours,
            use_gat=config["use_gat"],
            use_safety_field=config["use_safety_field"],
            use_lstm=config["use_lstm"],
            gat_heads=config["gat_heads"],
            gat_dim=config["gat_dim"],
            hidden=config["hidden"],
        )
        h = config["hidden"]
        self.upper = nn.Sequential(nn.Linear(h, 64), nn.ReLU(), nn.Linear(64, N_UPPER))
        self.lower = nn.Sequential(nn.Linear(h + N_UPPER, 64), nn.ReLU(), nn.Linear(64, N_LOWER))

    def forward(self, seq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., T, F) -> (Q_upper (..., 2), Q_lower for each upper choice (..., 2, 3));
        any leading dimensions (a batch; seeds first, stacked)."""
        return self.heads(self.encoder(seq))

    def forward_shifted(self, seq: torch.Tensor, next_seq: torch.Tensor):
        """``forward(seq)`` and, without gradient, ``forward(next_seq)``, sharing the
        frames the two histories have in common (:meth:`Encoder.forward_shifted`)."""
        z, next_z = self.encoder.forward_shifted(seq, next_seq)
        with torch.no_grad():
            next_q = self.heads(next_z)
        return self.heads(z), next_q

    def heads(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Encoding (..., hidden) -> (Q_upper, Q_lower), as :meth:`forward`."""
        q_upper = self.upper(z)
        onehots = torch.eye(N_UPPER, device=z.device)
        lead = z.shape[:-1]
        z2 = z.unsqueeze(-2).expand(*lead, N_UPPER, z.shape[-1])
        q_lower = self.lower(torch.cat([z2, onehots.expand(*lead, -1, -1)], dim=-1))
        return q_upper, q_lower


class PERHRL(TorchStateMixin, Method):
    """The paper's method: GAT + safety field + LSTM features, hierarchical DDQN, PER."""

    POLICY_MODULES = ("net",)
    TARGETS = {"target": "net"}
    STATE_ATTRS = ("epsilon", "beta", "decisions", "updates")

    name = "per-hrl"
    description = "PER-HRL (paper): GAT + safety field + LSTM, hierarchical DDQN, combined-TD PER"
    action_mode = "hierarchical"
    trainable = True

    @classmethod
    def default_config(cls) -> dict:
        return {
            "use_gat": True,
            "use_safety_field": True,
            "use_lstm": True,
            "prioritized": True,
            "seq_len": 4,
            "history_padding": "zeros",  # ours: before an episode's 4th decision
            "gat_heads": 2,
            "gat_dim": 32,
            "hidden": 64,
            "gamma": 0.99,  # 60 decisions per episode: 0.99^50 = 0.6 keeps the goal in view
            # ours: 5e-4, halved once after our first paper runs collapsed late and once
            # more by the same-budget learning-rate sweep (results/tune)
            "lr": 1.25e-4,
            "batch_size": 64,
            "buffer_size": 50_000,
            "learning_starts": 500,  # decisions before the first update
            "train_every": 2,  # decisions per gradient update (the update-to-data ratio)
            "target_update": 500,  # gradient updates between hard target syncs
            "grad_clip": 10.0,
            **EXPLORATION,
            "alpha": 0.6,
            "beta_start": 0.4,
            "threads": 1,
        }

    def __init__(self, observation_space, action_space, config=None, seed: int = 0) -> None:
        super().__init__(observation_space, action_space, config, seed)
        c = self.config
        seed_torch(seed, c["threads"])
        self.n_neighbours = observation_space["mask"].shape[0]
        self.feature_dim = feature_dim(self.n_neighbours)
        self.net = HierarchicalQNet(self.n_neighbours, c)
        self.target = HierarchicalQNet(self.n_neighbours, c)
        self.target.load_state_dict(self.net.state_dict())
        self.optimizer = adam(self.net.parameters(), c["lr"])
        t, f = c["seq_len"], self.feature_dim
        self.replay = ReplayBuffer(
            c["buffer_size"],
            {
                "seq": ((t, f), "float32"),
                "next_seq": ((t, f), "float32"),
                "upper": ((), "int64"),
                "lower": ((), "int64"),
                "reward": ((), "float32"),
                "done": ((), "float32"),
                "next_change_ok": ((), "float32"),  # lane change feasible at s'
            },
            prioritized=c["prioritized"],
            alpha=c["alpha"],
            seed=seed,
        )
        self.epsilon = c["eps_start"]
        self.beta = c["beta_start"]
        self.decisions = 0
        self.updates = 0
        self.history: deque[np.ndarray] = deque(maxlen=t)
        self._cached: tuple[int, np.ndarray] | None = None
        self._last_seq: np.ndarray | None = None
        self._values: dict[str, float] | None = None  # of the last greedy act
        self._attention: np.ndarray | None = None  # ... and its GAT weights
        self._stats: list[float] = []

    # -- acting ---------------------------------------------------------------------
    def schedule(self, episode: int, total: int) -> None:
        c = self.config
        self.epsilon = linear_epsilon(c, episode, total)
        self.beta = min(1.0, c["beta_start"] + (1.0 - c["beta_start"]) * episode / max(1, total))

    def reset(self) -> None:
        self.history.clear()
        self._cached = None
        self._values = None
        self._attention = None

    def _features(self, obs: dict) -> np.ndarray:
        if self._cached is not None and self._cached[0] == id(obs):
            return self._cached[1]
        return featurize(obs, with_field=self.config["use_safety_field"])

    def _sequence(self, frames) -> np.ndarray:
        return history_sequence(frames, self.config["seq_len"], self.config["history_padding"])

    def act(self, obs, deterministic: bool = True) -> int:
        explored = self.explore(obs, deterministic)
        if explored is not None:
            return explored
        with torch.no_grad():
            q_upper, q_lower = self.net(torch.from_numpy(self._last_seq)[None])
        action = self.greedy(obs, q_upper[0], q_lower[0])
        weights = self.net.encoder.last_attention  # (1, T, heads, 1, 1 + N): this sequence
        if weights is not None:  # the current step's, ego node's query; node j is row j - 1
            self._attention = weights[..., -1, :, 0, 1:].mean(dim=-2).reshape(-1).numpy().copy()
        return action

    def explore(self, obs, deterministic: bool) -> int | None:
        """The first half of :meth:`act`: the new history, and the random action of an
        exploring choice (None: the greedy action is due, of the history's values)."""
        self.history.append(self._features(obs))
        self._last_seq = self._sequence(self.history)
        self._values = None
        self._attention = None
        if not deterministic and self.rng.random() < self.epsilon:
            upper = int(self.rng.choice(np.flatnonzero(upper_mask(obs))))
            return encode(upper, int(self.rng.integers(N_LOWER)))
        return None

    def greedy(self, obs, q_upper: torch.Tensor, q_lower: torch.Tensor) -> int:
        """The second half: the greedy feasible action of the values (2,), (2, 3)."""
        allowed = upper_mask(obs)
        upper = int(np.argmax(np.where(allowed, q_upper.numpy(), -np.inf)))
        lower = int(q_lower[upper].argmax())
        self._values = {"upper": float(q_upper[upper]), "lower": float(q_lower[upper, lower])}
        return encode(upper, lower)

    def value_estimates(self) -> dict[str, float] | None:
        return self._values

    def attention(self) -> np.ndarray | None:
        return self._attention

    # -- learning -------------------------------------------------------------------
    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> dict:
        if self.remember(obs, action, reward, next_obs, terminated, truncated, info):
            return self.learn()
        return {}

    def remember(self, obs, action, reward, next_obs, terminated, truncated, info) -> bool:
        """Store the transition; whether a gradient update is due after it."""
        next_f = featurize(next_obs, with_field=self.config["use_safety_field"])
        self._cached = (id(next_obs), next_f)
        next_seq = self._sequence([*self.history, next_f])  # what act() sees next
        upper, lower = decode(action)
        assert self._last_seq is not None, "act() before observe()"
        self.replay.add(
            seq=self._last_seq, next_seq=next_seq, upper=upper, lower=lower,
            reward=reward, done=float(terminated),  # a truncation (if configured) bootstraps
            next_change_ok=float(upper_mask(next_obs)[LANE_CHANGE]),
        )  # fmt: skip
        self.decisions += 1
        c = self.config
        return len(self.replay) >= c["learning_starts"] and self.decisions % c["train_every"] == 0

    def learn(self) -> dict:
        """One gradient step of both levels on a (prioritized) batch."""
        c = self.config
        index, weights, b = self.replay.sample(c["batch_size"], self.beta)
        loss_u, loss_l, td_u, td_l = td_losses(self.net, self.target, batch_tensors(b, weights),
                                               c["gamma"])  # fmt: skip
        loss = loss_u + loss_l
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{self.name}: loss is {loss.item()} at update {self.updates}")
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.net.parameters(), c["grad_clip"])
        self.optimizer.step()
        self.updates += 1
        if self.updates % c["target_update"] == 0:
            self.target.load_state_dict(self.net.state_dict())
        self.replay.update_td(index, td_u.numpy(), td_l.numpy())
        return {
            "loss": float(loss.item()),
            "loss_upper": float(loss_u.item()),
            "loss_lower": float(loss_l.item()),
        }


def batch_tensors(b: dict[str, np.ndarray], weights: np.ndarray) -> dict[str, torch.Tensor]:
    """A replay sample (and its importance weights) as the tensors :func:`td_losses`
    reads; stacked samples of S seeds give (S, B, ...) tensors."""
    out = {k: torch.from_numpy(v) for k, v in b.items()}
    out["weights"] = torch.from_numpy(weights.astype(np.float32))
    return out


def td_losses(net: nn.Module, target: nn.Module, b: dict[str, torch.Tensor],
              gamma: float) -> tuple[torch.Tensor, ...]:  # fmt: skip
    """PER-HRL's update rule on a batch: (upper loss, lower loss, upper TD errors, lower
    TD errors), the losses importance-weighted Huber means over the batch. Any leading
    dimensions: for S stacked seeds, (S,) losses and (S, B) errors. ``net`` and
    ``target``: :class:`HierarchicalQNet` or S of them stacked."""
    upper, lower = b["upper"].unsqueeze(-1), b["lower"].unsqueeze(-1)
    not_done = 1.0 - b["done"]
    # the online net reads s and s' in one pass (their histories share all but one frame)
    shifted = net.forward_shifted(b["seq"], b["next_seq"])  # type: ignore[operator]
    (q_upper, q_lower_all), (next_upper_online, next_lower_online) = shifted
    q_u = q_upper.gather(-1, upper).squeeze(-1)
    q_l = q_lower_all.gather(-2, upper.unsqueeze(-1).expand(*upper.shape, N_LOWER))
    q_l = q_l.squeeze(-2).gather(-1, lower).squeeze(-1)
    with torch.no_grad():
        next_upper_target, next_lower_target = target(b["next_seq"])
        infeasible = torch.zeros_like(next_upper_online, dtype=torch.bool)
        infeasible[..., LANE_CHANGE] = b["next_change_ok"] < 0.5
        u_star = next_upper_online.masked_fill(infeasible, float("-inf")).argmax(dim=-1)
        u_pick = u_star.unsqueeze(-1)
        u_rows = u_pick.unsqueeze(-1).expand(*u_pick.shape, N_LOWER)
        l_star = next_lower_online.gather(-2, u_rows).squeeze(-2).argmax(dim=-1)
        y_u = reward_plus(b, gamma, not_done, next_upper_target.gather(-1, u_pick).squeeze(-1))
        lower_target = next_lower_target.gather(-2, u_rows).squeeze(-2)
        y_l = reward_plus(b, gamma, not_done, lower_target.gather(-1, l_star.unsqueeze(-1))
                          .squeeze(-1))  # fmt: skip
    w = b["weights"]
    loss_u = (w * F.smooth_l1_loss(q_u, y_u, reduction="none")).mean(dim=-1)
    loss_l = (w * F.smooth_l1_loss(q_l, y_l, reduction="none")).mean(dim=-1)
    return loss_u, loss_l, (y_u - q_u).detach(), (y_l - q_l).detach()


def reward_plus(b: dict[str, torch.Tensor], gamma: float, not_done: torch.Tensor,
                next_value: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """The one-step target r + γ (1 − done) V(s')."""
    return b["reward"] + gamma * not_done * next_value


class PERHRLSeeds(SeedLearners):
    """S PER-HRL learners of one configuration, learning together
    (:class:`rampbench.agents.seed_learners.SeedLearners`): one forward, backward and
    Adam step for all S per update, and their greedy choices in one forward."""

    MODULES = ("net", "target")
    OPTIMIZERS = {"optimizer": ("net",)}
    net: HierarchicalQNet
    target: HierarchicalQNet

    def act(self, observations: list[dict | None], deterministic: bool = False) -> list:
        """Each learner's action on its observation (ε-greedy unless ``deterministic``),
        None for an idle slot."""
        slots = [k for k, o in enumerate(observations) if o is not None]
        actions: list = [None] * self.seeds
        for k in slots:
            actions[k] = self.agents[k].explore(observations[k], deterministic)
        greedy = [k for k in slots if actions[k] is None]
        if not greedy:
            return actions
        seq = self.agents[greedy[0]]._last_seq
        seqs = np.stack([self.agents[k]._last_seq if k in greedy else seq
                         for k in range(self.seeds)])  # fmt: skip
        with torch.no_grad():
            q_upper, q_lower = self.net(torch.from_numpy(seqs)[:, None])
        for k in greedy:
            actions[k] = self.agents[k].greedy(observations[k], q_upper[k, 0], q_lower[k, 0])
        return actions

    def learn(self, due: list[int]) -> dict[int, dict]:
        agents, c = self.agents, self.config
        samples, batch = self.sample("replay", due, c["batch_size"], beta=True)
        loss_u, loss_l, td_u, td_l = td_losses(self.net, self.target, batch, c["gamma"])
        loss = loss_u + loss_l  # (S,)
        finite = torch.isfinite(loss).detach()
        active = self.active(due) & finite
        self.step("optimizer", loss, active, clip=c["grad_clip"])
        out: dict[int, dict] = {}
        for k in due:
            agent = agents[k]
            if not bool(finite[k]):
                out[k] = {"error": f"{agent.name}: loss is {float(loss[k].detach())} at update "
                                   f"{agent.updates}"}  # fmt: skip
                continue
            agent.updates += 1
            if agent.updates % c["target_update"] == 0:
                copy_seeds_(self.target, self.net, self.active([k]))
            agent.replay.update_td(samples[k][0], td_u[k].numpy(), td_l[k].numpy())  # type: ignore[index]
            out[k] = {"loss": float(loss[k].detach()), "loss_upper": float(loss_u[k].detach()),
                      "loss_lower": float(loss_l[k].detach())}  # fmt: skip
        return out


PERHRL.batched = PERHRLSeeds
