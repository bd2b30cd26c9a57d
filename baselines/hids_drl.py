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
    own_torch_stream,
    relation_features,
    seed_torch,
    soft_update,
)
from rampbench.agents.replay import ReplayBuffer
from rampbench.agents.seed_learners import SeedLearners, soft_update_seeds_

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
            # ours: 1e-3 halved by the same-budget learning-rate sweep on traffic 4
            # (results/tune: x0.5 scored 50.0 against x1's 30.0, cut-in 36.7 against 0.0)
            "actor_lr": 5e-4,
            "critic_lr": 5e-4,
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
        self.noise_stream = own_torch_stream()  # TD3's smoothing noise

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
        if self.remember(obs, action, reward, next_obs, terminated, truncated, info):
            return self.learn()
        return {}

    def remember(self, obs, action, reward, next_obs, terminated, truncated, info) -> bool:
        """Add the decision to its IDS segment, store the segment when it ends; whether
        an update is due (one per stored segment, once learning has started)."""
        seg = self._segment
        assert seg is not None, "act() before observe()"
        shaped = float(reward) + self.speed_shaping(next_obs)
        seg["r"] += (self.config["gamma"] ** seg["k"]) * shaped
        seg["k"] += 1
        done = terminated or truncated
        if seg["k"] < self.config["ids_every"] and not done:
            return False
        discount = 0.0 if terminated else self.config["gamma"] ** seg["k"]
        self.replay.add(s=seg["s"], a=[seg["a"]], r=seg["r"], s2=hids_state(next_obs),
                        discount=discount)  # fmt: skip
        self._segment = None if done else seg
        return len(self.replay) >= self.config["learning_starts"]

    def policy_noise(self, shape: torch.Size) -> torch.Tensor:
        """TD3's target-policy smoothing noise of one update, from this learner's own
        torch stream."""
        c = self.config
        noise = torch.randn(shape, generator=self.noise_stream) * c["policy_noise"]
        return noise.clamp(-c["noise_clip"], c["noise_clip"])

    def learn(self) -> dict:
        """One TD3 step: twin critics, smoothed target policy, delayed actor update."""
        c = self.config
        _, _, sample = self.replay.sample(c["batch_size"])
        b = {k: torch.from_numpy(v) for k, v in sample.items()}
        critic_loss = td3_critic_loss(self.actor_target, self.critics, self.critics_target, b,
                                      self.policy_noise(b["a"].shape))  # fmt: skip
        if not torch.isfinite(critic_loss):
            raise FloatingPointError(f"{self.name}: critic loss {critic_loss.item()}")
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        stats = {"loss": float(critic_loss.item())}
        if self.updates % c["policy_delay"] == 0:
            with frozen(self.critics[0]):
                actor_loss = actor_objective(self.actor, self.critics[0], b["s"],
                                             c["preact_penalty"])  # fmt: skip
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            soft_update(self.actor_target, self.actor, c["tau"])
            soft_update(self.critics_target, self.critics, c["tau"])
            stats["actor_loss"] = float(actor_loss.item())
        return stats


def td3_critic_loss(actor_target: nn.Module, critics: nn.ModuleList,
                    critics_target: nn.ModuleList, b: dict[str, torch.Tensor],
                    noise: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """TD3's critic loss on a batch: both critics' mean squared errors to the clipped
    double-Q target of the smoothed target policy (``noise``: its clipped noise), summed.
    Any leading dimensions: for S stacked seeds, (S,) losses."""
    s, a, s2 = b["s"], b["a"], b["s2"]
    with torch.no_grad():
        a2 = (actor_target(s2) + noise).clamp(-1.0, 1.0)
        q_next = torch.min(*[q(torch.cat([s2, a2], -1)) for q in critics_target])
        y = b["r"] + b["discount"] * q_next[..., 0]
    qs = [q(torch.cat([s, a], -1))[..., 0] for q in critics]
    return torch.stack([F.mse_loss(q, y, reduction="none").mean(dim=-1) for q in qs]).sum(dim=0)


class HIDSDRLSeeds(SeedLearners):
    """S HIDS-DRL learners of one configuration, learning together
    (:class:`rampbench.agents.seed_learners.SeedLearners`): one TD3 critic step for all
    due seeds, one actor step for those whose delayed actor update is due; each seed's
    smoothing noise from its own stream."""

    MODULES = ("actor", "actor_target", "critics", "critics_target")
    OPTIMIZERS = {"actor_opt": ("actor",), "critic_opt": ("critics",)}
    actor: nn.Sequential
    actor_target: nn.Sequential
    critics: nn.ModuleList
    critics_target: nn.ModuleList

    def learn(self, due: list[int]) -> dict[int, dict]:
        agents, c = self.agents, self.config
        _, b = self.sample("replay", due, c["batch_size"])
        shape = b["a"].shape[1:]
        noise = torch.stack([agents[k].policy_noise(shape) if k in due else torch.zeros(shape)
                             for k in range(self.seeds)])  # fmt: skip
        critic_loss = td3_critic_loss(self.actor_target, self.critics, self.critics_target, b,
                                      noise)  # fmt: skip
        finite = torch.isfinite(critic_loss).detach()
        active = self.active(due) & finite
        self.step("critic_opt", critic_loss, active)
        delayed = []
        for k in due:
            if bool(finite[k]):
                agents[k].updates += 1
                if agents[k].updates % c["policy_delay"] == 0:
                    delayed.append(k)
        actor_loss = None
        if delayed:
            on = self.active(delayed)
            with frozen(self.critics[0]):
                actor_loss = actor_objective(self.actor, self.critics[0], b["s"],
                                             c["preact_penalty"])  # fmt: skip
            self.step("actor_opt", actor_loss, on)
            soft_update_seeds_(self.actor_target, self.actor, c["tau"], on)
            soft_update_seeds_(self.critics_target, self.critics, c["tau"], on)
        out: dict[int, dict] = {}
        for k in due:
            if not bool(finite[k]):
                out[k] = {"error": f"{agents[k].name}: critic loss {float(critic_loss[k])}"}
                continue
            out[k] = {"loss": float(critic_loss[k].detach())}
            if actor_loss is not None and k in delayed:
                out[k]["actor_loss"] = float(actor_loss[k].detach())
        return out


HIDSDRL.batched = HIDSDRLSeeds
