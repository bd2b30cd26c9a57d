"""Value calibration of a trained run: the values a method learned against the returns
that actually followed.

A Q-learner's estimate for the action it takes greedily should be close to the
discounted return of the rest of the episode under that same greedy policy. A steady
gap is bias; estimates far outside the range the returns ever take mean the value
function has diverged, whatever the success rate says. ``rampbench diagnose --run DIR``
plays greedy episodes on their own seeds (neither training, validation nor evaluation
seeds) and compares, per decision, each value the method exposes through
:meth:`Method.value_estimates` with the discounted return from that decision on.

The same episodes also say where collisions happen — before any lane change started,
during one, or after one — and what the lane changes started into: the true gaps to the
leader and the follower in the target lane when the ego's target lane changed
(``info["lane_change_start"]``), whatever the ego sensed.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from rampbench.config import DIAGNOSTIC_SEED_START, EnvSettings
from rampbench.evaluation import make_env, play_episode
from rampbench.metrics import actor_pinned
from rampbench.scenarios.reward import EpisodeReward


def discounted_returns(rewards: list[float], gamma: float) -> np.ndarray:
    """G_t = r_t + γ G_{t+1} for every decision t of one episode."""
    out = np.zeros(len(rewards))
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def value_calibration(
    run: Path, episodes: int = 20, seed: int = DIAGNOSTIC_SEED_START, policy: str = "selected"
) -> dict:
    """Per-decision values of a run's policy against its discounted returns.

    Returns ``{"method", "gamma", "episodes", "decisions", "outcomes", "levels"}``, where
    ``levels`` maps each value name to the number of decisions it was given at, the mean
    value, mean return, mean and mean absolute error (value - return), the value's range
    and the returns' range, and the mean value and return at its first decision of an
    episode. A level that re-decides every k decisions (a segment) is compared at the
    decisions where it decides.
    """
    from rampbench.training import load_run

    agent, config = load_run(run, policy)
    gamma = agent.config.get("gamma")
    if gamma is None:
        raise ValueError(f"{config['method']} has no discount factor in its config")
    env = make_env(EnvSettings(**config["env_settings"]), agent.action_mode)
    values: dict[str, list[float]] = {}
    targets: dict[str, list[float]] = {}  # the return that followed each value
    first: dict[str, list[tuple[float, float]]] = {}
    outcomes: dict[str, int] = {}
    starts: list[dict] = []  # every lane-change start, with its episode's outcome
    phases: dict[str, int] = {}  # collisions by the lane-change phase they happened in
    decisions = 0
    actor: list[float] = []  # the continuous level's outputs, if any
    for ep in range(episodes):
        rewards: list[float] = []
        estimates: list[dict[str, float] | None] = []
        episode_starts: list[dict] = []

        def before_step(obs, action, estimates=estimates) -> None:
            estimates.append(agent.value_estimates())
            output = agent.actor_output()
            if output is not None:
                actor.append(float(output))

        def after_step(reward: float, info: dict, rewards=rewards, starts=episode_starts) -> None:
            rewards.append(reward)
            if info.get("lane_change_start"):
                starts.append(dict(info["lane_change_start"]))

        info = play_episode(env, agent, seed + ep, before_step=before_step,
                            after_step=after_step).info  # fmt: skip
        for start in episode_starts:
            start["outcome"] = info["outcome"]
        starts += episode_starts
        if info["outcome"] == "collision":
            phase = ("during a lane change" if info["changing_lane"]
                     else "after a lane change" if episode_starts
                     else "before any lane change")  # fmt: skip
            phases[phase] = phases.get(phase, 0) + 1
        g = discounted_returns(rewards, gamma)
        seen: set[str] = set()
        for t, estimate in enumerate(estimates):
            for name, v in (estimate or {}).items():
                values.setdefault(name, []).append(v)
                targets.setdefault(name, []).append(float(g[t]))
                if name not in seen:  # the level's first value of the episode
                    first.setdefault(name, []).append((v, float(g[t])))
                    seen.add(name)
        decisions += len(rewards)
        outcomes[info["outcome"]] = outcomes.get(info["outcome"], 0) + 1
    if not values:
        raise ValueError(f"{config['method']} exposes no value estimates")
    levels: dict[str, dict] = {}
    for name, series in values.items():
        q, g = np.asarray(series), np.asarray(targets[name])
        f = np.asarray(first[name])
        levels[name] = {
            "decisions": int(len(q)),
            "mean_value": float(q.mean()),
            "mean_return": float(g.mean()),
            "mean_error": float((q - g).mean()),
            "mean_abs_error": float(np.abs(q - g).mean()),
            "value_range": [float(q.min()), float(q.max())],
            "return_range": [float(g.min()), float(g.max())],
            "first_value": float(f[:, 0].mean()),
            "first_return": float(f[:, 1].mean()),
        }
    return {
        "method": config["method"],
        "variant": config.get("variant"),
        "scenario": config["scenario"],
        "policy": policy,
        "gamma": gamma,
        "episodes": episodes,
        "seed": seed,
        "decisions": decisions,
        "outcomes": outcomes,
        "levels": levels,
        "actor": actor_summary(actor),
        "lane_changes": lane_change_summary(
            starts,
            phases,
            decision_s=1.0 / env.unwrapped.config["policy_frequency"],
            is_unsafe=EpisodeReward(env.unwrapped.config["reward"]).is_unsafe_start,
        ),
    }


def actor_summary(outputs: list[float]) -> dict | None:
    """The range of a continuous level's outputs over the greedy episodes, and whether
    it sat at one bound throughout (pinned: a saturated actor); None without one."""
    if not outputs:
        return None
    low, high = min(outputs), max(outputs)
    return {"min": low, "max": high, "pinned": actor_pinned(low, high)}


def _median(values: list[float]) -> float | None:
    finite = [v for v in values if not np.isnan(v)]
    return float(np.median(finite)) if finite else None


def lane_change_summary(
    starts: list[dict], phases: dict[str, int], decision_s: float, short_m: float = 5.0,
    is_unsafe: Callable[[dict], bool] | None = None,
) -> dict:  # fmt: skip
    """Lane-change starts and collisions of diagnostic episodes: how many starts, how
    many in the first decision (``decision_s`` long) and how many of those episodes
    ended in a collision, how many into a short gap (leader
    or follower under ``short_m`` bumper to bumper) and how many of those episodes ended
    in a collision, the median gaps (None without any), and the collisions by phase.
    With ``is_unsafe`` (eq. 7 v3's rule, :meth:`EpisodeReward.is_unsafe_start`), also
    how many starts it calls unsafe (``unsafe``; None without it)."""

    def shortest(s: dict) -> float:
        return min((g for g in (s["lead_gap"], s["lag_gap"]) if not np.isnan(g)),
                   default=float("inf"))  # fmt: skip

    short = [s for s in starts if shortest(s) < short_m]
    first = [s for s in starts if s["time"] <= decision_s + 1e-9]
    return {
        "starts": len(starts),
        "first_decision": len(first),
        "first_decision_collided": sum(s["outcome"] == "collision" for s in first),
        "short_gap_m": short_m,
        "short_gap": len(short),
        "short_gap_collided": sum(s["outcome"] == "collision" for s in short),
        "unsafe": None if is_unsafe is None else sum(map(is_unsafe, starts)),
        "median_lead_gap": _median([s["lead_gap"] for s in starts]),
        "median_lag_gap": _median([s["lag_gap"] for s in starts]),
        "collisions": dict(sorted(phases.items())),
    }
