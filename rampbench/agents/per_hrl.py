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
        """(B, T, F) -> (Q_upper (B, 2), Q_lower for each upper choice (B, 2, 3))."""
        return self.heads(self.encoder(seq))

    def forward_shifted(self, seq: torch.Tensor, next_seq: torch.Tensor):
        """``forward(seq)`` and, without gradient, ``forward(next_seq)``, sharing the
        frames the two histories have in common (:meth:`Encoder.forward_shifted`)."""
        z, next_z = self.encoder.forward_shifted(seq, next_seq)
        with torch.no_grad():
            next_q = self.heads(next_z)
        return self.heads(z), next_q

    def heads(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Encoding (B, hidden) -> (Q_upper, Q_lower), as :meth:`forward`."""
        q_upper = self.upper(z)
        onehots = torch.eye(N_UPPER, device=z.device)
        z2 = z[:, None, :].expand(-1, N_UPPER, -1)
        q_lower = self.lower(torch.cat([z2, onehots.expand(len(z), -1, -1)], dim=-1))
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
        self.history.append(self._features(obs))
        seq = self._sequence(self.history)
        self._last_seq = seq
        self._values = None
        self._attention = None
        allowed = upper_mask(obs)
        if not deterministic and self.rng.random() < self.epsilon:
            upper = int(self.rng.choice(np.flatnonzero(allowed)))
            return encode(upper, int(self.rng.integers(N_LOWER)))
        with torch.no_grad():
            q_upper, q_lower = self.net(torch.from_numpy(seq)[None])
        upper = int(np.argmax(np.where(allowed, q_upper[0].numpy(), -np.inf)))
        lower = int(q_lower[0, upper].argmax())
        self._values = {"upper": float(q_upper[0, upper]), "lower": float(q_lower[0, upper, lower])}
        weights = self.net.encoder.last_attention  # (T, heads, 1, 1 + N) of this sequence
        if weights is not None:  # the current step's, ego node's query; node j is row j - 1
            self._attention = weights[-1, :, 0, 1:].mean(dim=0).numpy().copy()
        return encode(upper, lower)

    def value_estimates(self) -> dict[str, float] | None:
        return self._values

    def attention(self) -> np.ndarray | None:
        return self._attention

    # -- learning -------------------------------------------------------------------
    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> dict:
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
        if len(self.replay) >= c["learning_starts"] and self.decisions % c["train_every"] == 0:
            return self.learn()
        return {}

    def learn(self) -> dict:
        """One gradient step of both levels on a (prioritized) batch."""
        c = self.config
        index, weights, b = self.replay.sample(c["batch_size"], self.beta)
        seq = torch.from_numpy(b["seq"])
        next_seq = torch.from_numpy(b["next_seq"])
        upper = torch.from_numpy(b["upper"])
        lower = torch.from_numpy(b["lower"])
        reward = torch.from_numpy(b["reward"])
        not_done = 1.0 - torch.from_numpy(b["done"])
        rows = torch.arange(len(index))

        # the online net reads s and s' in one pass (their histories share all but one frame)
        (q_upper, q_lower_all), (next_upper_online, next_lower_online) = self.net.forward_shifted(
            seq, next_seq
        )
        q_u = q_upper[rows, upper]
        q_l = q_lower_all[rows, upper, lower]
        with torch.no_grad():
            next_upper_target, next_lower_target = self.target(next_seq)
            infeasible = torch.zeros_like(next_upper_online, dtype=torch.bool)
            infeasible[:, LANE_CHANGE] = torch.from_numpy(b["next_change_ok"]) < 0.5
            u_star = next_upper_online.masked_fill(infeasible, float("-inf")).argmax(dim=1)
            l_star = next_lower_online[rows, u_star].argmax(dim=1)
            y_u = reward + c["gamma"] * not_done * next_upper_target[rows, u_star]
            y_l = reward + c["gamma"] * not_done * next_lower_target[rows, u_star, l_star]
        w = torch.from_numpy(weights.astype(np.float32))
        loss_u = (w * F.smooth_l1_loss(q_u, y_u, reduction="none")).mean()
        loss_l = (w * F.smooth_l1_loss(q_l, y_l, reduction="none")).mean()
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
        td_u = (y_u - q_u).detach().numpy()
        td_l = (y_l - q_l).detach().numpy()
        self.replay.update_td(index, td_u, td_l)
        return {
            "loss": float(loss.item()),
            "loss_upper": float(loss_u.item()),
            "loss_lower": float(loss_l.item()),
        }
