"""D3QN-DDPG (Peng, Zhang, Zhou, Li, IEEE T-ITS 2022), reimplemented on rampbench.

From the abstract: two layers trained together — an upper dueling double DQN deciding
lane changes with a lane-change benefit function and a dangerous-action shield, and a
lower DDPG producing continuous car-following speed.

Our reading (marked in :meth:`D3QNDDPG.default_config`): both levels see the 3 relevant
vehicles' relations and the ego features (time left included) of
``rampbench.agents.common``; the upper level chooses {lane keep, lane change} at every
decision (the common 2 Hz; ``upper_every`` > 1 holds its choice that many decisions)
with Q = V + A - mean(A) and double targets; the shield is consulted at every decision
and masks "change" when a lane change is impossible here or is unsafe by eq. 7's own
definition (a sensed target-lane gap under ``lc_safe_gap_m`` = 5 m, or closing with a
TTC under ``lc_safe_ttc_s`` = 2 s: the thresholds of ``rampbench.scenarios.reward``, the
one definition of "unsafe" here), in acting and in the target's argmax. The upper
reward adds a benefit term to the scenario's eq.-7 reward when a change is started: in
[0, 1], the target lane's speed gain over the ego lane (normalized by the limit,
clipped at 0) plus a bonus while the goal lane is still ahead, clipped at 1 — paid once
per started change, so an episode's benefit stays within ``SHAPING_PER_EPISODE``. (A
first version decided every 5 decisions and held a KEEP chosen while the shield was
closed for the whole segment: stopped at the lane end its 3 s TTC never opened, and
37.5 % of its cut-in episodes timed out with "change" preferred by its own Q
values.)

The lower DDPG actor outputs the target acceleration in [-5, 5] m/s² from the state and
the upper decision; its reward is eq. 7 plus speed tracking, jerk and short-headway
terms, each in [0, 1] and weighted so that a whole episode of them stays under
``SHAPING_PER_EPISODE`` (a third of the collision penalty; with larger weights, first
used here, chasing the speed limit paid more than a collision cost, and the policy
learned to crash). The shared planner (moderate lookahead) and PID execute both. The
actor's loss carries a small penalty on its pre-tanh output (``preact_penalty``, as
HER's ``action_l2``), so that it cannot drift deep into tanh's flat tails, where its
gradient vanishes and the output stays pinned at a bound whatever the critic says.
Exploration follows the shared schedule of ``rampbench.agents.common.EXPLORATION``:
ε-greedy upper; below, a share ε of the accelerations is uniform, each held for up to
4 s (``ContinuousExploration``), the rest the actor's plus Gaussian noise. The lower
level's next state carries the upper choice the greedy policy makes there (the one its
next action would be conditioned on), not the choice of the decision just taken.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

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
from rampbench.agents.seed_learners import SeedLearners, copy_seeds_, soft_update_seeds_
from rampbench.scenarios.reward import default_config as reward_defaults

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
        return self.value(h) + a - a.mean(dim=-1, keepdim=True)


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
            "upper_every": 1,  # decisions per upper decision: 1, the common 2 Hz (ours)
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
            "preact_penalty": PREACT_PENALTY,  # ours: against a saturated actor
            "max_accel": 5.0,
            "hidden": 256,
            "benefit_weight": 0.05,  # ours: per started change, the benefit in [0, 1]
            "goal_bonus": 0.5,  # ours: the benefit's share for a change toward the goal
            # the shield: eq. 7's unsafe-start thresholds, the one definition of "unsafe"
            "shield_gap_m": reward_defaults()["lc_safe_gap_m"],
            "shield_ttc_s": reward_defaults()["lc_safe_ttc_s"],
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
        self._actor_output: float | None = None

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
        c = self.config
        danger = gap_is_dangerous(obs, c["shield_ttc_s"], c["shield_gap_m"])
        return np.array([1.0, 0.0 if danger else 1.0], dtype=np.float32)

    def benefit(self, obs: dict) -> float:
        """The lane-change benefit, in [0, 1]: the target lane's speed gain over the
        ego's (normalized by the limit, clipped at 0) plus ``goal_bonus`` while the goal
        lane is still ahead, clipped at 1."""
        _, lane, target = ego_lanes(obs)
        limit = max(float(obs["ego"][EGO["speed_limit"]]), 1.0)
        own = speed_of(lane_neighbours(obs, lane)[0]) or limit
        other = speed_of(lane_neighbours(obs, target)[0]) or limit
        bonus = self.config["goal_bonus"] if obs["ego"][EGO["lanes_to_goal"]] > 0 else 0.0
        return float(min(1.0, max(0.0, (other - own) / limit) + bonus))

    def _upper_choice(self, s: np.ndarray, mask: np.ndarray, deterministic: bool) -> int:
        if not deterministic and self.rng.random() < self.epsilon:
            return int(self.rng.choice(np.flatnonzero(mask)))
        u, q = self._greedy_upper(s, mask)
        self._values["upper"] = q
        return u

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        c = self.config
        self._values = {}
        self._greedy_lower = None
        s = d3qn_state(obs)
        mask = self.shield(obs)
        # a segment ends after `upper_every` decisions, or at once when the shield's verdict
        # changed: the upper level is free to re-decide the moment a gap opens or closes
        if (self._segment is None or self._steps % c["upper_every"] == 0
                or self._segment["mask"][CHANGE] != mask[CHANGE]):  # fmt: skip
            if self._segment is not None:
                self._close_segment(s, mask, terminated=False)
            u = self._upper_choice(s, mask, deterministic)
            self._segment = {"s": s, "u": u, "r": 0.0, "k": 0, "mask": mask}
        self._steps += 1
        u = self._segment["u"]
        changing = obs["ego"][EGO["target_lane_id"]] != obs["ego"][EGO["lane_id"]]
        # the shield also holds back a not-yet-started change
        u_exec = KEEP if mask[CHANGE] == 0 and not changing else u
        if u_exec == CHANGE and not changing:  # a change starts: its benefit, once
            self._segment["r"] += c["benefit_weight"] * self.benefit(obs)
        s_low = np.concatenate([s, np.eye(2, dtype=np.float32)[u]])
        with torch.no_grad():
            a = float(self.actor(torch.from_numpy(s_low)[None])[0, 0])
        if not deterministic:
            a = self.exploration(a, self.rng, self.epsilon)
        else:
            self._greedy_lower = (s_low, a)
        self._lower = {"s": s_low, "a": a}
        self._actor_output = a if deterministic else None
        v = float(obs["ego"][EGO["speed"]])
        limit = float(obs["ego"][EGO["speed_limit"]])
        accel = a * c["max_accel"]
        target_speed = float(np.clip(v + accel * c["command_horizon_s"], 0.0, limit))
        lookahead = max(10.0, c["lookahead_s"] * v)
        return np.array([float(u_exec == CHANGE), lookahead, target_speed], dtype=np.float32)

    def actor_output(self) -> float | None:
        """The actor's acceleration of the last greedy act, in [-1, 1]."""
        return self._actor_output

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
        if self.remember(obs, action, reward, next_obs, terminated, truncated, info):
            return self.learn()
        return {}

    def remember(self, obs, action, reward, next_obs, terminated, truncated, info) -> bool:
        """Store the lower transition (and the upper one, at a segment's end); whether
        an update is due after it."""
        c = self.config
        seg, low = self._segment, self._lower
        assert seg is not None and low is not None, "act() before observe()"
        done = terminated or truncated
        s2 = d3qn_state(next_obs)
        mask2 = self.shield(next_obs)
        # lower level: every decision; its next state carries the upper choice made there
        u2 = seg["u"] if terminated else self._greedy_upper(s2, mask2)[0]
        s2_low = np.concatenate([s2, np.eye(2, dtype=np.float32)[u2]])
        self.lower_replay.add(
            s=low["s"], a=[low["a"]],
            r=self.lower_reward(next_obs, reward, low["a"] * c["max_accel"]),
            s2=s2_low, discount=0.0 if terminated else c["gamma"],
        )  # fmt: skip
        # upper level: over its `upper_every` decisions
        seg["r"] += (c["gamma"] ** seg["k"]) * float(reward)
        seg["k"] += 1
        if seg["k"] >= c["upper_every"] or done:
            self._close_segment(s2, mask2, terminated)
        # learning starts after the same number of decisions as the other methods (the
        # upper buffer holds one segment per `upper_every` decisions: one batch suffices)
        return (len(self.lower_replay) >= c["learning_starts"]
                and len(self.upper_replay) >= c["batch_size"])  # fmt: skip

    def _greedy_upper(self, s: np.ndarray, mask: np.ndarray) -> tuple[int, float]:
        """The upper level's best allowed action at ``s`` and its Q."""
        with torch.no_grad():
            q = self.upper(torch.from_numpy(s)[None])[0].numpy()
        u = int(np.argmax(np.where(mask > 0, q, -np.inf)))
        return u, float(q[u])

    def _close_segment(self, s2: np.ndarray, mask2: np.ndarray, terminated: bool) -> None:
        """Store the upper transition of the segment so far (its ``k`` decisions) and
        end it; a segment cut short by the shield is stored as far as it went."""
        seg = self._segment
        if seg is None or seg["k"] == 0:  # nothing observed (greedy play): nothing to store
            self._segment = None
            return
        self.upper_replay.add(
            s=seg["s"], u=seg["u"], r=seg["r"], s2=s2, mask2=mask2,
            discount=0.0 if terminated else self.config["gamma"] ** seg["k"],
        )  # fmt: skip
        self._segment = None

    def learn(self) -> dict:
        """One step of both levels: shielded dueling DDQN, then DDPG."""
        c = self.config
        _, _, upper = self.upper_replay.sample(c["batch_size"])
        _, _, lower = self.lower_replay.sample(c["batch_size"])
        b = {k: torch.from_numpy(v) for k, v in upper.items()}
        lb = {k: torch.from_numpy(v) for k, v in lower.items()}
        loss_u = upper_loss(self.upper, self.upper_target, b)
        critic_loss = lower_critic_loss(self.actor_target, self.critic, self.critic_target, lb)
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
            actor_loss = actor_objective(self.actor, self.critic, lb["s"], c["preact_penalty"])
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


def upper_loss(upper: nn.Module, upper_target: nn.Module,
               b: dict[str, torch.Tensor]) -> torch.Tensor:  # fmt: skip
    """The upper level's shielded dueling double-DQN loss on a batch (Huber, mean over
    the batch): the online argmax over the actions the shield allowed at s', valued by
    the target. Any leading dimensions: for S stacked seeds, (S,) losses."""
    q = upper(b["s"]).gather(-1, b["u"].unsqueeze(-1)).squeeze(-1)
    with torch.no_grad():
        online = upper(b["s2"]).masked_fill(b["mask2"] < 0.5, float("-inf"))
        u_star = online.argmax(dim=-1, keepdim=True)
        y = b["r"] + b["discount"] * upper_target(b["s2"]).gather(-1, u_star).squeeze(-1)
    return F.smooth_l1_loss(q, y, reduction="none").mean(dim=-1)


def lower_critic_loss(actor_target: nn.Module, critic: nn.Module, critic_target: nn.Module,
                      b: dict[str, torch.Tensor]) -> torch.Tensor:  # fmt: skip
    """DDPG's critic loss on a batch of the lower level (mean squared error to the
    target actor's bootstrapped value). Any leading dimensions, as :func:`upper_loss`."""
    with torch.no_grad():
        s2 = b["s2"]
        next_q = critic_target(torch.cat([s2, actor_target(s2)], -1))[..., 0]
        y = b["r"] + b["discount"] * next_q
    q = critic(torch.cat([b["s"], b["a"]], -1))[..., 0]
    return F.mse_loss(q, y, reduction="none").mean(dim=-1)


class D3QNDDPGSeeds(SeedLearners):
    """S D3QN-DDPG learners of one configuration, learning together
    (:class:`rampbench.agents.seed_learners.SeedLearners`): per update one step of each
    of the three networks for all due seeds."""

    MODULES = ("upper", "upper_target", "actor", "actor_target", "critic", "critic_target")
    OPTIMIZERS = {"upper_opt": ("upper",), "actor_opt": ("actor",), "critic_opt": ("critic",)}
    upper: nn.Module
    upper_target: nn.Module
    actor: nn.Sequential
    actor_target: nn.Sequential
    critic: nn.Module
    critic_target: nn.Module

    def learn(self, due: list[int]) -> dict[int, dict]:
        agents, c = self.agents, self.config
        _, b = self.sample("upper_replay", due, c["batch_size"])
        _, lb = self.sample("lower_replay", due, c["batch_size"])
        loss_u = upper_loss(self.upper, self.upper_target, b)
        critic_loss = lower_critic_loss(self.actor_target, self.critic, self.critic_target,
                                        lb)  # fmt: skip
        finite = (torch.isfinite(loss_u) & torch.isfinite(critic_loss)).detach()
        active = self.active(due) & finite
        self.step("upper_opt", loss_u, active, clip=c["grad_clip"])
        self.step("critic_opt", critic_loss, active)
        with frozen(self.critic):
            actor_loss = actor_objective(self.actor, self.critic, lb["s"],
                                         c["preact_penalty"])  # fmt: skip
        self.step("actor_opt", actor_loss, active)
        soft_update_seeds_(self.actor_target, self.actor, c["tau"], active)
        soft_update_seeds_(self.critic_target, self.critic, c["tau"], active)
        out: dict[int, dict] = {}
        for k in due:
            agent = agents[k]
            if not bool(finite[k]):
                out[k] = {"error": f"{agent.name}: non-finite loss at update {agent.updates}"}
                continue
            agent.updates += 1
            if agent.updates % c["target_update"] == 0:
                copy_seeds_(self.upper_target, self.upper, self.active([k]))
            u, q = float(loss_u[k].detach()), float(critic_loss[k].detach())
            out[k] = {"loss": u + q, "loss_upper": u, "critic_loss": q,
                      "actor_loss": float(actor_loss[k].detach())}  # fmt: skip
        return out


D3QNDDPG.batched = D3QNDDPGSeeds
