"""D3QN-DDPG (Peng, Zhang, Zhou, Li, IEEE T-ITS 2022), reimplemented on rampbench.

From the abstract: two layers trained together — an upper dueling double DQN deciding
lane changes with a lane-change benefit function and a dangerous-action shield, and a
lower DDPG producing continuous car-following speed.

Our reading (marked in :meth:`D3QNDDPG.default_config`): both levels see the 3 relevant
vehicles' relations and the ego features (time left included) of
``rampbench.agents.common``; the upper level chooses {lane keep, lane change} every
``upper_every`` decisions with Q = V + A - mean(A) and double targets over
``upper_every``-step transitions; the shield masks "change" when a lane change is
impossible here or a target-lane gap is under 5 m or closing with TTC under 3 s (in
acting and in the target's argmax); the upper reward adds a benefit term — the
normalized speed gain of the target lane over the ego lane plus a bonus while the goal
lane is still ahead — to the scenario's eq.-7 reward. The lower DDPG actor outputs the
target acceleration in [-5, 5] m/s² from the state and the upper decision; its reward is
eq. 7 plus speed tracking, jerk and short-headway terms, each in [0, 1] and weighted so
that a whole episode of them stays under ``SHAPING_PER_EPISODE`` (a third of the
collision penalty; with larger weights, first used here, chasing the speed limit paid
more than a collision cost, and the policy learned to crash). The shared planner
(moderate lookahead) and PID execute both. Exploration follows the shared schedule of
``rampbench.agents.common.EXPLORATION``: ε-greedy upper; below, a share ε of the
accelerations is uniform, each held for up to 4 s (``ContinuousExploration``), the rest
the actor's plus Gaussian noise.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from rampbench.agents.base import EGO, Method
from rampbench.agents.common import (
    EXPLORATION,
    ContinuousExploration,
    TorchStateMixin,
    adam,
    critic_value,
    ego_features,
    ego_lanes,
    frozen,
    gap_is_dangerous,
    hard_update,
    hold_choices,
    lane_neighbours,
    linear_epsilon,
    mlp,
    relation_features,
    seed_torch,
    soft_update,
    speed_of,
)
from rampbench.agents.replay import ReplayBuffer

STATE_DIM = 19  # relation_features (12) + ego_features (7)
KEEP, CHANGE = 0, 1


def d3qn_state(obs: dict) -> np.ndarray:
    return np.concatenate([relation_features(obs), ego_features(obs)])


class DuelingQ(nn.Module):
    """Q(s, ·) = V(s) + A(s, ·) - mean A(s, ·)."""

    def __init__(self, in_dim: int, n_actions: int, hidden: int) -> None:
        super().__init__()
        self.body = mlp([in_dim, hidden, hidden], out_activation=nn.ReLU)
        self.value = nn.Linear(hidden, 1)
        self.advantage = nn.Linear(hidden, n_actions)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        h = self.body(s)
        a = self.advantage(h)
        return self.value(h) + a - a.mean(dim=1, keepdim=True)


class D3QNDDPG(TorchStateMixin, Method):
    """Upper dueling double DQN with shield and benefit; lower DDPG acceleration."""

    POLICY_MODULES = ("upper", "actor", "critic")
    TARGETS = {"upper_target": "upper", "actor_target": "actor", "critic_target": "critic"}
    STATE_ATTRS = ("epsilon", "updates")

    name = "d3qn-ddpg"
    description = "D3QN-DDPG (Peng et al. 2022): shielded dueling DDQN lane change + DDPG speed"
    action_mode = "command"
    trainable = True

    @classmethod
    def default_config(cls) -> dict:
        return {
            "upper_every": 5,  # decisions per upper decision
            "gamma": 0.99,  # ours: the same discount as every method here
            "upper_lr": 5e-4,
            "actor_lr": 1e-4,
            "critic_lr": 1e-3,
            "tau": 0.005,
            "batch_size": 64,
            "buffer_size": 50_000,
            "learning_starts": 500,  # decisions (lower-level transitions), as for PER-HRL
            "target_update": 500,
            **EXPLORATION,  # upper ε-greedy; lower a held uniform action for a share ε
            "explore_hold": hold_choices(1),  # lower: up to 8 decisions (4 s)
            "action_noise": 0.1,  # Gaussian, in the [-1, 1] actor scale, otherwise
            "max_accel": 5.0,
            "hidden": 256,
            "benefit_weight": 0.05,  # ours
            "goal_bonus": 0.05,  # ours: benefit of a change while the goal lane is ahead
            "shield_ttc_s": 3.0,
            # ours: lower-level shaping per decision, each term in [0, 1] times its weight;
            # the weights sum to at most SHAPING_PER_EPISODE / decisions per episode, so a
            # whole episode of shaping never outweighs eq. 7's outcome terms
            "speed_weight": 0.004,  # |v - limit| / limit
            "jerk_weight": 0.002,  # |Δ acceleration| / (2 max_accel)
            "headway_weight": 0.002,  # time headway under 1 s
            "lookahead_s": 1.8,
            "command_horizon_s": 0.4,
            "grad_clip": 10.0,
            "threads": 1,
        }

    def __init__(self, observation_space, action_space, config=None, seed: int = 0) -> None:
        super().__init__(observation_space, action_space, config, seed)
        c = self.config
        seed_torch(seed, c["threads"])
        h = c["hidden"]
        self.upper = DuelingQ(STATE_DIM, 2, h)
        self.upper_target = DuelingQ(STATE_DIM, 2, h)
        self.actor = mlp([STATE_DIM + 2, h, h, 1], out_activation=nn.Tanh)
        self.actor_target = mlp([STATE_DIM + 2, h, h, 1], out_activation=nn.Tanh)
        self.critic = mlp([STATE_DIM + 3, h, h, 1])
        self.critic_target = mlp([STATE_DIM + 3, h, h, 1])
        for target, source in ((self.upper_target, self.upper), (self.actor_target, self.actor),
                               (self.critic_target, self.critic)):  # fmt: skip
            hard_update(target, source)
        self.upper_opt = adam(self.upper.parameters(), c["upper_lr"])
        self.actor_opt = adam(self.actor.parameters(), c["actor_lr"])
        self.critic_opt = adam(self.critic.parameters(), c["critic_lr"])
        self.upper_replay = ReplayBuffer(
            c["buffer_size"],
            {"s": ((STATE_DIM,), "float32"), "u": ((), "int64"), "r": ((), "float32"),
             "s2": ((STATE_DIM,), "float32"), "mask2": ((2,), "float32"),
             "discount": ((), "float32")},
            prioritized=False, seed=seed,
        )  # fmt: skip
        self.lower_replay = ReplayBuffer(
            c["buffer_size"],
            {"s": ((STATE_DIM + 2,), "float32"), "a": ((1,), "float32"),
             "r": ((), "float32"), "s2": ((STATE_DIM + 2,), "float32"),
             "discount": ((), "float32")},
            prioritized=False, seed=seed + 1,
        )  # fmt: skip
        self.epsilon = c["eps_start"]
        self.exploration = ContinuousExploration(c["explore_hold"], c["action_noise"])
        self.updates = 0
        self._steps = 0
        self._segment: dict | None = None
        self._lower: dict | None = None
        self._last_accel = 0.0
        self._values: dict[str, float] = {}  # the upper Q of this decision, if it chose
        self._greedy_lower: tuple[np.ndarray, float] | None = None  # valued on request

    # -- acting ---------------------------------------------------------------------
    def schedule(self, episode: int, total: int) -> None:
        self.epsilon = linear_epsilon(self.config, episode, total)

    def reset(self) -> None:
        self._steps = 0
        self._segment = None
        self._lower = None
        self._last_accel = 0.0
        self.exploration.reset()

    def shield(self, obs: dict) -> np.ndarray:
        """1 for allowed upper actions: "change" is masked when dangerous."""
        danger = gap_is_dangerous(obs, self.config["shield_ttc_s"])
        return np.array([1.0, 0.0 if danger else 1.0], dtype=np.float32)

    def benefit(self, obs: dict) -> float:
        """Speed gain of the target lane over the ego's (normalized) + goal-lane bonus."""
        _, lane, target = ego_lanes(obs)
        limit = max(float(obs["ego"][EGO["speed_limit"]]), 1.0)
        own = speed_of(lane_neighbours(obs, lane)[0]) or limit
        other = speed_of(lane_neighbours(obs, target)[0]) or limit
        bonus = self.config["goal_bonus"] if obs["ego"][EGO["lanes_to_goal"]] > 0 else 0.0
        return (other - own) / limit + bonus

    def _upper_choice(self, s: np.ndarray, mask: np.ndarray, deterministic: bool) -> int:
        if not deterministic and self.rng.random() < self.epsilon:
            return int(self.rng.choice(np.flatnonzero(mask)))
        with torch.no_grad():
            q = self.upper(torch.from_numpy(s)[None])[0].numpy()
        u = int(np.argmax(np.where(mask > 0, q, -np.inf)))
        self._values["upper"] = float(q[u])
        return u

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        c = self.config
        self._values = {}
        self._greedy_lower = None
        s = d3qn_state(obs)
        mask = self.shield(obs)
        if self._segment is None or self._steps % c["upper_every"] == 0:
            u = self._upper_choice(s, mask, deterministic)
            self._segment = {"s": s, "u": u, "r": 0.0, "k": 0}
            if u == CHANGE:
                self._segment["r"] += c["benefit_weight"] * self.benefit(obs)
        self._steps += 1
        u = self._segment["u"]
        if mask[CHANGE] == 0 and obs["ego"][EGO["target_lane_id"]] == obs["ego"][EGO["lane_id"]]:
            u_exec = KEEP  # the shield also holds back a not-yet-started change
        else:
            u_exec = u
        s_low = np.concatenate([s, np.eye(2, dtype=np.float32)[u]])
        with torch.no_grad():
            a = float(self.actor(torch.from_numpy(s_low)[None])[0, 0])
        if not deterministic:
            a = self.exploration(a, self.rng, self.epsilon)
        else:
            self._greedy_lower = (s_low, a)
        self._lower = {"s": s_low, "a": a}
        v = float(obs["ego"][EGO["speed"]])
        limit = float(obs["ego"][EGO["speed_limit"]])
        accel = a * c["max_accel"]
        target_speed = float(np.clip(v + accel * c["command_horizon_s"], 0.0, limit))
        lookahead = max(10.0, c["lookahead_s"] * v)
        return np.array([float(u_exec == CHANGE), lookahead, target_speed], dtype=np.float32)

    def value_estimates(self) -> dict[str, float] | None:
        """Upper Q at the decisions that choose a lane action, lower critic Q at every
        greedy decision; both include this method's shaping (benefit term, lower
        shaping) besides eq. 7."""
        values = dict(self._values)
        if self._greedy_lower is not None:
            values["lower"] = critic_value(self.critic, *self._greedy_lower)
        return values or None

    # -- learning -------------------------------------------------------------------
    def lower_reward(self, next_obs: dict, reward: float, accel: float) -> float:
        c = self.config
        ego = next_obs["ego"]
        v, limit = float(ego[EGO["speed"]]), max(float(ego[EGO["speed_limit"]]), 1.0)
        lead, _ = lane_neighbours(next_obs, int(round(float(ego[EGO["lane_id"]]))))
        short = 0.0
        if lead is not None and v > 1.0:
            short = float((float(lead[0]) - 5.0) / v < 1.0)
        jerk = abs(accel - self._last_accel) / (2 * c["max_accel"])
        self._last_accel = accel
        return (
            reward
            - c["speed_weight"] * min(1.0, abs(v - limit) / limit)
            - (c["jerk_weight"] * jerk)
            - c["headway_weight"] * short
        )

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> dict:
        c = self.config
        seg, low = self._segment, self._lower
        assert seg is not None and low is not None, "act() before observe()"
        done = terminated or truncated
        s2 = d3qn_state(next_obs)
        # lower level: every decision
        s2_low = np.concatenate([s2, np.eye(2, dtype=np.float32)[seg["u"]]])
        self.lower_replay.add(
            s=low["s"], a=[low["a"]],
            r=self.lower_reward(next_obs, reward, low["a"] * c["max_accel"]),
            s2=s2_low, discount=0.0 if terminated else c["gamma"],
        )  # fmt: skip
        # upper level: over its `upper_every` decisions
        seg["r"] += (c["gamma"] ** seg["k"]) * float(reward)
        seg["k"] += 1
        if seg["k"] >= c["upper_every"] or done:
            self.upper_replay.add(
                s=seg["s"], u=seg["u"], r=seg["r"], s2=s2, mask2=self.shield(next_obs),
                discount=0.0 if terminated else c["gamma"] ** seg["k"],
            )  # fmt: skip
            self._segment = None
        # learning starts after the same number of decisions as the other methods (the
        # upper buffer holds one segment per `upper_every` decisions: one batch suffices)
        if (len(self.lower_replay) >= c["learning_starts"]
                and len(self.upper_replay) >= c["batch_size"]):  # fmt: skip
            return self.learn()
        return {}

    def learn(self) -> dict:
        """One step of both levels: shielded dueling DDQN, then DDPG."""
        c = self.config
        # upper
        _, _, b = self.upper_replay.sample(c["batch_size"])
        s, u = torch.from_numpy(b["s"]), torch.from_numpy(b["u"])
        s2, mask2 = torch.from_numpy(b["s2"]), torch.from_numpy(b["mask2"])
        rows = torch.arange(len(u))
        q = self.upper(s)[rows, u]
        with torch.no_grad():
            online = self.upper(s2).masked_fill(mask2 < 0.5, float("-inf"))
            u_star = online.argmax(dim=1)
            y = (
                torch.from_numpy(b["r"])
                + torch.from_numpy(b["discount"]) * (self.upper_target(s2)[rows, u_star])
            )
        loss_u = F.smooth_l1_loss(q, y)
        # lower
        _, _, lb = self.lower_replay.sample(c["batch_size"])
        ls, la = torch.from_numpy(lb["s"]), torch.from_numpy(lb["a"])
        ls2 = torch.from_numpy(lb["s2"])
        with torch.no_grad():
            y_l = (
                torch.from_numpy(lb["r"])
                + torch.from_numpy(lb["discount"])
                * (self.critic_target(torch.cat([ls2, self.actor_target(ls2)], 1))[:, 0])
            )
        critic_loss = F.mse_loss(self.critic(torch.cat([ls, la], 1))[:, 0], y_l)
        if not (torch.isfinite(loss_u) and torch.isfinite(critic_loss)):
            raise FloatingPointError(f"{self.name}: non-finite loss at update {self.updates}")
        self.upper_opt.zero_grad()
        loss_u.backward()
        nn.utils.clip_grad_norm_(self.upper.parameters(), c["grad_clip"])
        self.upper_opt.step()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        with frozen(self.critic):
            actor_loss = -self.critic(torch.cat([ls, self.actor(ls)], 1)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        soft_update(self.actor_target, self.actor, c["tau"])
        soft_update(self.critic_target, self.critic, c["tau"])
        self.updates += 1
        if self.updates % c["target_update"] == 0:
            hard_update(self.upper_target, self.upper)
        return {"loss": float(loss_u.item() + critic_loss.item()),
                "loss_upper": float(loss_u.item()), "critic_loss": float(critic_loss.item()),
                "actor_loss": float(actor_loss.item())}  # fmt: skip
