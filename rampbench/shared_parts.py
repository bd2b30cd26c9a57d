"""Versions of the parts every method shares — the traffic model, the planner with its
car following, eq. 7 — as runs and evaluations record them. A run continues only on the
versions it started with; the report lists the versions its tables rest on."""

from __future__ import annotations

from rampbench.control.planner import PLANNER_VERSION
from rampbench.traffic.flow import TRAFFIC_VERSION

Parts = tuple[str, str, str]  # (traffic, planner, reward)


def of_run(config: dict) -> Parts:
    """What a run's ``config.json`` records: the planner's version since planner 2 (whose
    config has car following), the traffic's since traffic 2; older runs had traffic 1,
    planner 1 and eq. 7 v1."""
    env = config.get("env_config", {})
    planner = env.get("planner_version", 2 if "following" in env else 1)
    reward = config.get("env_settings", {}).get("reward", "v1")
    return str(env.get("traffic_version", 1)), str(planner), str(reward)


def of_evaluation(summary: dict) -> Parts:
    """What an ``eval_summary.json`` records (the same defaults for older ones)."""
    return (
        str(summary.get("traffic_version", 1)),
        str(summary.get("planner_version", 1)),
        str(summary.get("reward_version", "v1")),
    )


def current(reward: str) -> Parts:
    """The versions this code runs, with eq. 7 as ``reward``."""
    return str(TRAFFIC_VERSION), str(PLANNER_VERSION), str(reward)


def describe(parts: Parts) -> str:
    traffic, planner, reward = parts
    return f"traffic {traffic} / planner {planner} / reward {reward}"
