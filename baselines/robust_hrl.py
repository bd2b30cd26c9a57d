"""Robust-HRL (Naveed, Qiao, Dolan, ITSC 2021), reimplemented on rampbench.

From the paper and its authors' code: an options network {lane follow/wait, lane change}
and a planner network choosing one of 3 waypoints for that option (here: the shared
planner's danger / moderate / safe classes), tracked by the shared PID; a 14-value state
(plus the time left, ours) over a 3-step history through an LSTM (-> 256 -> 64 -> Q);
Gaussian input noise (σ = 0.1) in training; hierarchical double DQN with target
networks; uniform replay; a hybrid reward; exploration ε adapted by reward.

Our choices (not fixed by the paper), marked in :meth:`RobustHRL.default_config`:
LSTM width 256; the options level learns from the scenario's eq.-7 reward and the
planner level from the hybrid reward = eq.-7 reward + time penalty + progress reward
- exp(-d / d_safe) for an unsafe leader distance, each term in [0, 1] and weighted so
that a whole episode of them stays under ``SHAPING_PER_EPISODE`` (with the first
weights, 0.01 per metre of progress alone paid about +4 an episode, more than any
outcome of eq. 7); γ = 0.99 as for every method here
(our first reading of the paper took 0.9, which at 2 Hz decisions discounts the goal
away); the
ε adaptation compares the mean return of the last ``eps_window`` episodes with the
window before it. Reads top to bottom: networks, acting, learning, state.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from rampbench.agents.base import EGO, Method
from rampbench.agents.common import (
    DECISION_S,
    EpisodeReturns,
    TorchStateMixin,
    adam,
    hard_update,
    history_sequence,
    lane_neighbours,
    mlp,
    own_torch_stream,
    relation_features,
    seed_torch,
    speed_of,
    time_left,
    upper_mask,
)
from rampbench.agents.replay import ReplayBuffer
from rampbench.agents.seed_learners import SeedLearners, copy_seeds_
from rampbench.control.planner import LANE_CHANGE, decode, encode
from rampbench.features.lstm import lstm_last_output

STATE_DIM = 15  # ego speed, ego lane offset to the goal, 3 vehicles x 4; time left


def robust_state(obs: dict) -> np.ndarray:
    """The paper's 14 values — ego speed, ego lane, and for the 3 relevant vehicles
    speed, distance, distance / safety threshold and lane (relative to the ego's) — and
    the time left (ours, as for every method here: our time limit is terminal)."""
    ego = obs["ego"]
    head = np.array([ego[EGO["speed"]] / 30.0, ego[EGO["lanes_to_goal"]]], dtype=np.float32)
    return np.concatenate([head, relation_features(obs), [time_left(obs)]]).astype(np.float32)


class RecurrentQ(nn.Module):
    """History (B, T, in) -> LSTM (tanh) -> 256 -> 64 -> Q (n_out)."""

    def __init__(self, in_dim: int, n_out: int, lstm: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(in_dim, lstm, batch_first=True)
        self.head = mlp([lstm, 256, 64, n_out])

    def forward(self, seq: torch.Tensor) -> torch.Tensor:
        return self.head(lstm_last_output(self.lstm, seq))


class RobustHRL(TorchStateMixin, Method):
    """Options {follow/wait, change} + planner {3 waypoints}, hierarchical DDQN."""

    POLICY_MODULES = ("options", "planner")
    TARGETS = {"options_target": "options", "planner_target": "planner"}
    STATE_ATTRS = ("epsilon", "returns", "decisions", "updates")

    name = "robust-hrl"
    description = "Robust-HRL (Naveed et al. 2021): options + planner DDQN, LSTM, input noise"
    action_mode = "hierarchical"
    trainable = True

    @classmethod
    def default_config(cls) -> dict:
        return {
            "history": 3,
            "history_padding": "zeros",  # ours: before an episode's 3rd decision
            "lstm": 256,  # ours: the authors' code uses 512 or 256
            "input_noise": 0.1,
            "gamma": 0.99,  # ours (see module docstring)
            "lr": 2.5e-4,  # ours: 5e-4 halved by the learning-rate sweep (results/tune)
            "batch_size": 64,
            "buffer_size": 50_000,
            "learning_starts": 500,
            "train_every": 2,
            "target_update": 500,
            "grad_clip": 10.0,
            "eps_start": 1.0,
            "eps_min": 0.05,
            "eps_max": 1.0,
            "eps_factor": 0.9,  # ours: shrink or grow ε by this per window
            "eps_window": 20,  # ours: episodes per reward window
            # ours: hybrid planner reward terms per decision, each in [0, 1] times its
            # weight; the weights sum to at most SHAPING_PER_EPISODE / decisions per
            # episode, so a whole episode of shaping never outweighs eq. 7's outcomes
            "time_penalty": 0.004,
            "progress_weight": 0.002,  # metres advanced / (speed limit x decision period)
            "unsafe_weight": 0.002,  # exp(-d / d_safe) for a leader closer than d_safe
            "decision_s": DECISION_S,  # the scenarios' 2 Hz policy frequency
            "threads": 1,
        }

    def __init__(self, observation_space, action_space, config=None, seed: int = 0) -> None:
        super().__init__(observation_space, action_space, config, seed)
        c = self.config
        seed_torch(seed, c["threads"])
        self.options = RecurrentQ(STATE_DIM, 2, c["lstm"])
        self.planner = RecurrentQ(STATE_DIM + 2, 3, c["lstm"])
        self.options_target = RecurrentQ(STATE_DIM, 2, c["lstm"])
        self.planner_target = RecurrentQ(STATE_DIM + 2, 3, c["lstm"])
        hard_update(self.options_target, self.options)
        hard_update(self.planner_target, self.planner)
        params = list(self.options.parameters()) + list(self.planner.parameters())
        self.optimizer = adam(params, c["lr"])
        t = c["history"]
        self.replay = ReplayBuffer(
            c["buffer_size"],
            {
                "seq": ((t, STATE_DIM), "float32"),
                "next_seq": ((t, STATE_DIM), "float32"),
                "option": ((), "int64"),
                "waypoint": ((), "int64"),
                "reward_option": ((), "float32"),
                "reward_planner": ((), "float32"),
                "done": ((), "float32"),
                "next_change_ok": ((), "float32"),  # lane change feasible at s'
            },
            prioritized=False,
            seed=seed,
        )
        self.epsilon = c["eps_start"]
        self._values: dict[str, float] | None = None  # of the last greedy act
        self.returns = EpisodeReturns()
        self.history: deque[np.ndarray] = deque(maxlen=t)
        self.decisions = 0
        self.updates = 0
        self._last_seq: np.ndarray | None = None
        self.noise_stream = own_torch_stream()  # the input noise of its updates

    # -- acting ---------------------------------------------------------------------
    def _sequence(self, frames) -> np.ndarray:
        return history_sequence(frames, self.config["history"], self.config["history_padding"])

    def schedule(self, episode: int, total: int) -> None:
        """Reward-adaptive ε: shrink when the last window's mean return beats the one
        before, grow otherwise."""
        c, done = self.config, self.returns.finished
        w = c["eps_window"]
        if len(done) >= 2 * w and len(done) % w == 0:
            recent, before = np.mean(done[-w:]), np.mean(done[-2 * w : -w])
            factor = c["eps_factor"] if recent > before else 1.0 / c["eps_factor"]
            self.epsilon = float(np.clip(self.epsilon * factor, c["eps_min"], c["eps_max"]))

    def reset(self) -> None:
        self.history.clear()

    def _q(self, seq: np.ndarray, allowed: np.ndarray) -> tuple[int, int]:
        with torch.no_grad():
            s = torch.from_numpy(seq)[None]
            q_option = self.options(s)[0]
            option = int(np.argmax(np.where(allowed, q_option.numpy(), -np.inf)))
            onehot = F.one_hot(torch.tensor([option]), 2).float()
            planner_in = torch.cat([s, onehot[:, None, :].expand(-1, s.shape[1], -1)], dim=-1)
            q_planner = self.planner(planner_in)[0]
            waypoint = int(q_planner.argmax())
        # the planner's value includes its hybrid-reward terms (at most
        # SHAPING_PER_EPISODE over an episode) besides eq. 7
        self._values = {"option": float(q_option[option]), "planner": float(q_planner[waypoint])}
        return option, waypoint

    def act(self, obs, deterministic: bool = True) -> int:
        self._values = None
        self.history.append(robust_state(obs))
        seq = self._sequence(self.history)
        self._last_seq = seq
        allowed = upper_mask(obs)  # the scenario's feasible options
        if not deterministic:
            if self.rng.random() < self.epsilon:
                option = int(self.rng.choice(np.flatnonzero(allowed)))
                return encode(option, int(self.rng.integers(3)))
            seq = seq + self.rng.normal(0.0, self.config["input_noise"], seq.shape).astype(
                np.float32
            )  # training-time input noise, the paper's robustness device
        choice = self._q(seq, allowed)
        if not deterministic:
            self._values = None  # values of noisy inputs are not the policy's
        return encode(*choice)

    def value_estimates(self) -> dict[str, float] | None:
        return self._values

    # -- learning -------------------------------------------------------------------
    def hybrid_reward(self, obs: dict, next_obs: dict, reward: float) -> float:
        """Planner reward: eq. 7 + time penalty + progress - exp(-d/d_safe) when unsafe."""
        c = self.config
        limit = max(float(next_obs["ego"][EGO["speed_limit"]]), 1.0)
        advanced = float(next_obs["ego"][EGO["x"]] - obs["ego"][EGO["x"]])
        progress = min(1.0, max(0.0, advanced / (limit * c["decision_s"])))
        v = float(next_obs["ego"][EGO["speed"]])
        lane = int(round(float(next_obs["ego"][EGO["lane_id"]])))
        lead, _ = lane_neighbours(next_obs, lane)
        unsafe = 0.0
        if lead is not None:
            d = float(lead[0]) - 5.0
            d_safe = max(5.0, 1.5 * max(v, speed_of(lead)))
            if d < d_safe:
                unsafe = float(np.exp(-max(d, 0.0) / d_safe))
        return (
            reward
            - c["time_penalty"]
            + c["progress_weight"] * progress
            - (c["unsafe_weight"] * unsafe)
        )

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> dict:
        if self.remember(obs, action, reward, next_obs, terminated, truncated, info):
            return self.learn()
        return {}

    def remember(self, obs, action, reward, next_obs, terminated, truncated, info) -> bool:
        """Store the transition; whether a gradient update is due after it."""
        option, waypoint = decode(action)
        assert self._last_seq is not None, "act() before observe()"
        next_seq = self._sequence([*self.history, robust_state(next_obs)])  # act()'s next
        self.replay.add(
            seq=self._last_seq, next_seq=next_seq, option=option,
            waypoint=waypoint, reward_option=reward,
            reward_planner=self.hybrid_reward(obs, next_obs, reward), done=float(terminated),
            next_change_ok=float(upper_mask(next_obs)[LANE_CHANGE]),
        )  # fmt: skip
        self.returns.add(reward, terminated or truncated)
        self.decisions += 1
        c = self.config
        return len(self.replay) >= c["learning_starts"] and self.decisions % c["train_every"] == 0

    def input_noise(self, shape: torch.Size) -> torch.Tensor:
        """The training-time input noise of one update's batch, from this learner's own
        torch stream."""
        return self.config["input_noise"] * torch.randn(shape, generator=self.noise_stream)

    def learn(self) -> dict:
        """Double-DQN step of both networks on a uniform batch (noisy inputs)."""
        c = self.config
        _, _, b = self.replay.sample(c["batch_size"])
        batch = {k: torch.from_numpy(v) for k, v in b.items()}
        batch["seq"] = batch["seq"] + self.input_noise(batch["seq"].shape)
        loss_o, loss_p = td_losses(self.options, self.planner, self.options_target,
                                   self.planner_target, batch, c["gamma"])  # fmt: skip
        loss = loss_o + loss_p
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{self.name}: loss is {loss.item()} at update {self.updates}")
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(
            list(self.options.parameters()) + list(self.planner.parameters()), c["grad_clip"]
        )
        self.optimizer.step()
        self.updates += 1
        if self.updates % c["target_update"] == 0:
            hard_update(self.options_target, self.options)
            hard_update(self.planner_target, self.planner)
        return {"loss": float(loss.item()), "loss_options": float(loss_o.item()),
                "loss_planner": float(loss_p.item())}  # fmt: skip


def planner_q(net: nn.Module, seq: torch.Tensor, option: torch.Tensor) -> torch.Tensor:
    """The planner's Q (..., 3) of a history (..., T, in) under an option (...,): the
    option one-hot appended to every frame."""
    onehot = F.one_hot(option, 2).float().unsqueeze(-2).expand(*seq.shape[:-1], 2)
    return net(torch.cat([seq, onehot], dim=-1))


def td_losses(options: nn.Module, planner: nn.Module, options_target: nn.Module,
              planner_target: nn.Module, b: dict[str, torch.Tensor],
              gamma: float) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """Robust-HRL's update rule on a batch (its inputs already noised): the options and
    planner Huber losses, means over the batch; double-DQN targets, the options' argmax
    over the feasible options at s', the planner's under that option. Any leading
    dimensions: for S stacked seeds, (S,) losses."""
    seq, next_seq = b["seq"], b["next_seq"]
    option, waypoint = b["option"].unsqueeze(-1), b["waypoint"].unsqueeze(-1)
    not_done = 1.0 - b["done"]
    q_o = options(seq).gather(-1, option).squeeze(-1)
    q_p = planner_q(planner, seq, b["option"]).gather(-1, waypoint).squeeze(-1)
    with torch.no_grad():
        next_options = options(next_seq)
        infeasible = torch.zeros_like(next_options, dtype=torch.bool)
        infeasible[..., LANE_CHANGE] = b["next_change_ok"] < 0.5
        o_star = next_options.masked_fill(infeasible, float("-inf")).argmax(dim=-1)
        next_o = options_target(next_seq).gather(-1, o_star.unsqueeze(-1)).squeeze(-1)
        y_o = b["reward_option"] + gamma * not_done * next_o
        p_star = planner_q(planner, next_seq, o_star).argmax(dim=-1, keepdim=True)
        next_p = planner_q(planner_target, next_seq, o_star).gather(-1, p_star).squeeze(-1)
        y_p = b["reward_planner"] + gamma * not_done * next_p
    loss_o = F.smooth_l1_loss(q_o, y_o, reduction="none").mean(dim=-1)
    loss_p = F.smooth_l1_loss(q_p, y_p, reduction="none").mean(dim=-1)
    return loss_o, loss_p


class RobustHRLSeeds(SeedLearners):
    """S Robust-HRL learners of one configuration, learning together
    (:class:`rampbench.agents.seed_learners.SeedLearners`): one forward, backward and
    Adam step of both networks for all S per update; each seed's input noise from its
    own stream."""

    MODULES = ("options", "planner", "options_target", "planner_target")
    OPTIMIZERS = {"optimizer": ("options", "planner")}
    options: nn.Module
    planner: nn.Module
    options_target: nn.Module
    planner_target: nn.Module

    def learn(self, due: list[int]) -> dict[int, dict]:
        agents, c = self.agents, self.config
        _, batch = self.sample("replay", due, c["batch_size"])
        shape = batch["seq"].shape[1:]
        noise = [agents[k].input_noise(shape) if k in due else torch.zeros(shape)
                 for k in range(self.seeds)]  # fmt: skip
        batch["seq"] = batch["seq"] + torch.stack(noise)
        loss_o, loss_p = td_losses(self.options, self.planner, self.options_target,
                                   self.planner_target, batch, c["gamma"])  # fmt: skip
        loss = loss_o + loss_p
        finite = torch.isfinite(loss).detach()
        active = self.active(due) & finite
        self.step("optimizer", loss, active, clip=c["grad_clip"])
        out: dict[int, dict] = {}
        for k in due:
            agent = agents[k]
            if not bool(finite[k]):
                out[k] = {"error": f"{agent.name}: loss is {float(loss[k])} at update "
                                   f"{agent.updates}"}  # fmt: skip
                continue
            agent.updates += 1
            if agent.updates % c["target_update"] == 0:
                copy_seeds_(self.options_target, self.options, self.active([k]))
                copy_seeds_(self.planner_target, self.planner, self.active([k]))
            out[k] = {"loss": float(loss[k].detach()), "loss_options": float(loss_o[k].detach()),
                      "loss_planner": float(loss_p[k].detach())}  # fmt: skip
        return out


RobustHRL.batched = RobustHRLSeeds
