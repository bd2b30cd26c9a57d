"""HIDS-DRL (Zhang, Sun, Wang, Sun, IEEE OJ-ITS 2023), reimplemented on rampbench.

From the abstract: deep RL outputs an *instantaneous desired speed* (IDS); rule-based
car-following and a three-stage lane-change model driven by the IDS do the rest.

Our reading (marked in :meth:`HIDSDRL.default_config`): the high level is **TD3** (twin
critics, target-policy smoothing, delayed actor updates) choosing the IDS in
[``ids_min``, speed limit] every ``ids_every`` decisions (1 Hz at 2 Hz decisions); its
transitions span those decisions (rewards summed with discounting, γ^k bootstrap). The
low level is the rule-based reference's driver with desired speed = IDS: IDM
car-following, and the three stages — motivation (the goal lane), gap acceptance
(headways + kinematic MOBIL safety), execution (the shared planner waypoint and PID) —
reused from ``baselines.rule_based``, not copied. The state is the 3 relevant vehicles'
relations and the ego features (time left included) of ``rampbench.agents.common``.
Exploration follows the shared schedule of ``rampbench.agents.common.EXPLORATION``: a
share ε of the IDS choices is uniform, each held for up to 4 s
(``ContinuousExploration``), the rest the actor's plus Gaussian noise (TD3's uniform
warm-up, annealed). Held, because an IDS re-drawn every second averages out: with
per-second draws the cut-in actor settled on the slowest IDS, where the learned critic
was flat in the action (a faster second changes nothing when every later second is
slow).

Against a saturated actor (ours): the actor's loss carries the small penalty on its
pre-tanh output that every actor-critic level here carries
(``rampbench.agents.common.actor_objective``, ``PREACT_PENALTY``). Without it the first
paper runs' actors drifted deep into tanh's tails (a pre-tanh median of −94 on one
seed, 7 to 22 on the others), where the gradient is exactly zero in float32: the IDS sat
at a bound for the whole evaluation — the slowest on one seed (0 % success), the speed
limit on the others (the rule-based driver at full speed) — whichever bound luck chose.
The IDS level's reward is eq. 7 plus the speed-tracking term of D3QN-DDPG's lower level
(``speed_weight`` × |v − limit| / limit per decision, bounded the same way), so both
continuous levels are shaped alike.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from baselines.rule_based import RuleBasedMethod
from rampbench.agents.base import EGO, Method
from rampbench.agents.common import (
    EXPLORATION,
    PREACT_PENALTY,
    ContinuousExploration,
    TorchStateMixin,
    actor_objective,
    adam,
    critic_value,
    ego_features,
    frozen,
    hard_update,
    hold_choices,
    linear_epsilon,
    mlp,
    relation_features,
    seed_torch,
    soft_update,
)
from rampbench.agents.replay import ReplayBuffer

STATE_DIM = 19  # relation_features (12) + ego_features (7)


def hids_state(obs: dict) -> np.ndarray:
    return np.concatenate([relation_features(obs), ego_features(obs)])


class HIDSDRL(TorchStateMixin, Method):
    """TD3 sets the desired speed of an IDM + three-stage lane-change driver."""

    POLICY_MODULES = ("actor", "critics")
    TARGETS = {"actor_target": "actor", "critics_target": "critics"}
    STATE_ATTRS = ("epsilon", "updates")

    name = "hids-drl"
    description = "HIDS-DRL (Zhang et al. 2023): TD3 sets IDM's desired speed, rule lane changes"
    action_mode = "command"
    trainable = True

    @classmethod
    def default_config(cls) -> dict:
        return {
            "ids_every": 2,  # ours: decisions per IDS choice (1 Hz)
            "ids_min": 5.0,  # [m/s] ours
            "gamma": 0.99,
            "actor_lr": 1e-3,
            "critic_lr": 1e-3,
            "tau": 0.005,
            "batch_size": 64,
            "buffer_size": 50_000,
            "learning_starts": 250,  # IDS segments: 500 decisions, as for the other methods
            **EXPLORATION,  # a held uniform IDS for a share ε of choices (shared schedule)
            "explore_hold": hold_choices(2),  # up to 4 IDS choices (4 s)
            "exploration_noise": 0.2,  # in the [-1, 1] action scale, otherwise
            "policy_noise": 0.2,
            "noise_clip": 0.5,
            "policy_delay": 2,
            "preact_penalty": PREACT_PENALTY,  # ours: against a saturated actor
            "speed_weight": 0.004,  # ours: D3QN-DDPG's lower-level speed term, per decision
            "hidden": 256,
            "threads": 1,
        }

    def __init__(self, observation_space, action_space, config=None, seed: int = 0) -> None:
        super().__init__(observation_space, action_space, config, seed)
        c = self.config
        seed_torch(seed, c["threads"])
        h = c["hidden"]
        self.actor = mlp([STATE_DIM, h, h, 1], out_activation=nn.Tanh)
        self.actor_target = mlp([STATE_DIM, h, h, 1], out_activation=nn.Tanh)
        self.critics = nn.ModuleList([mlp([STATE_DIM + 1, h, h, 1]) for _ in range(2)])
        self.critics_target = nn.ModuleList([mlp([STATE_DIM + 1, h, h, 1]) for _ in range(2)])
        hard_update(self.actor_target, self.actor)
        hard_update(self.critics_target, self.critics)
        self.actor_opt = adam(self.actor.parameters(), c["actor_lr"])
        self.critic_opt = adam(self.critics.parameters(), c["critic_lr"])
        self.replay = ReplayBuffer(
            c["buffer_size"],
            {
                "s": ((STATE_DIM,), "float32"), "a": ((1,), "float32"),
                "r": ((), "float32"), "s2": ((STATE_DIM,), "float32"),
                "discount": ((), "float32"),
            },
            prioritized=False, seed=seed,
        )  # fmt: skip
        self.driver = RuleBasedMethod(observation_space, action_space, seed=seed)
        self.updates = 0
        self.epsilon = c["eps_start"]
        self.exploration = ContinuousExploration(c["explore_hold"], c["exploration_noise"])
        self._segment: dict | None = None  # the IDS decision being carried out
        self._greedy_ids: tuple[np.ndarray, float] | None = None  # valued on request
        self._actor_output: float | None = None
        self._steps = 0

    # -- acting ---------------------------------------------------------------------
    def ids_of(self, a: float, limit: float) -> float:
        lo = self.config["ids_min"]
        return lo + (float(a) + 1.0) / 2.0 * max(limit - lo, 0.0)

    def schedule(self, episode: int, total: int) -> None:
        self.epsilon = linear_epsilon(self.config, episode, total)

    def reset(self) -> None:
        self._segment = None
        self._steps = 0
        self.exploration.reset()

    def _choose(self, s: np.ndarray, deterministic: bool) -> float:
        with torch.no_grad():
            a = float(self.actor(torch.from_numpy(s)[None])[0, 0])
        if deterministic:
            return a
        return self.exploration(a, self.rng, self.epsilon)

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        self._greedy_ids = None
        if self._segment is None or self._steps % self.config["ids_every"] == 0:
            s = hids_state(obs)
            self._segment = {"s": s, "a": self._choose(s, deterministic), "r": 0.0, "k": 0}
            if deterministic:
                self._greedy_ids = (s, self._segment["a"])
        self._actor_output = self._segment["a"] if deterministic else None
        self._steps += 1
        limit = float(obs["ego"][EGO["speed_limit"]])
        view = dict(obs, ego=obs["ego"].copy())
        view["ego"][EGO["speed_limit"]] = min(self.ids_of(self._segment["a"], limit), limit)
        return self.driver.act(view, deterministic=True)

    def actor_output(self) -> float | None:
        """The IDS in force after the last greedy act, in the actor's [-1, 1] scale."""
        return self._actor_output

    def speed_shaping(self, next_obs: dict) -> float:
        """−``speed_weight`` × |v − limit| / limit (at most 1): D3QN-DDPG's speed term."""
        ego = next_obs["ego"]
        v, limit = float(ego[EGO["speed"]]), max(float(ego[EGO["speed_limit"]]), 1.0)
        return -self.config["speed_weight"] * min(1.0, abs(v - limit) / limit)

    def value_estimates(self) -> dict[str, float] | None:
        """Q of the IDS chosen at this decision (None between IDS choices)."""
        if self._greedy_ids is None:
            return None
        return {"ids": critic_value(self.critics[0], *self._greedy_ids)}

    # -- learning -------------------------------------------------------------------
    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> dict:
        seg = self._segment
        assert seg is not None, "act() before observe()"
        shaped = float(reward) + self.speed_shaping(next_obs)
        seg["r"] += (self.config["gamma"] ** seg["k"]) * shaped
        seg["k"] += 1
        done = terminated or truncated
        if seg["k"] < self.config["ids_every"] and not done:
            return {}
        discount = 0.0 if terminated else self.config["gamma"] ** seg["k"]
        self.replay.add(s=seg["s"], a=[seg["a"]], r=seg["r"], s2=hids_state(next_obs),
                        discount=discount)  # fmt: skip
        self._segment = None if done else seg
        if len(self.replay) >= self.config["learning_starts"]:
            return self.learn()
        return {}

    def learn(self) -> dict:
        """One TD3 step: twin critics, smoothed target policy, delayed actor update."""
        c = self.config
        _, _, b = self.replay.sample(c["batch_size"])
        s, a = torch.from_numpy(b["s"]), torch.from_numpy(b["a"])
        r, s2 = torch.from_numpy(b["r"]), torch.from_numpy(b["s2"])
        discount = torch.from_numpy(b["discount"])
        with torch.no_grad():
            noise = (torch.randn_like(a) * c["policy_noise"]).clamp(
                -c["noise_clip"], c["noise_clip"]
            )
            a2 = (self.actor_target(s2) + noise).clamp(-1.0, 1.0)
            q_next = torch.min(*[q(torch.cat([s2, a2], 1)) for q in self.critics_target])
            y = r + discount * q_next[:, 0]
        qs = [q(torch.cat([s, a], 1))[:, 0] for q in self.critics]
        critic_loss = torch.stack([F.mse_loss(q, y) for q in qs]).sum()
        if not torch.isfinite(critic_loss):
            raise FloatingPointError(f"{self.name}: critic loss {critic_loss.item()}")
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        stats = {"loss": float(critic_loss.item())}
        if self.updates % c["policy_delay"] == 0:
            with frozen(self.critics[0]):
                actor_loss = actor_objective(self.actor, self.critics[0], s, c["preact_penalty"])
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            soft_update(self.actor_target, self.actor, c["tau"])
            soft_update(self.critics_target, self.critics, c["tau"])
            stats["actor_loss"] = float(actor_loss.item())
        return stats
