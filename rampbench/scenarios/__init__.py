"""Ramp scenarios on highway-env, as gymnasium environments (registered by ``import
rampbench``: ``rampbench.ENV_ENTRY_POINTS``)."""

from rampbench.scenarios.ramp_env import (
    EGO_FEATURES,
    OUTCOMES,
    REWARD_COMPONENTS,
    CutInEnv,
    CutOutEnv,
    RampEnv,
)
from rampbench.traffic.flow import DENSITIES

ENV_IDS = {"cut-in": "rampbench/CutIn-v0", "cut-out": "rampbench/CutOut-v0"}
SCENARIOS = tuple(ENV_IDS)


def make(scenario: str, config: dict | None = None, render_mode: str | None = None) -> RampEnv:
    """The unwrapped environment of a scenario name ('cut-in' or 'cut-out')."""
    if scenario not in ENV_IDS:
        raise ValueError(f"unknown scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")
    cls = CutInEnv if scenario == "cut-in" else CutOutEnv
    return cls(config=config, render_mode=render_mode)


__all__ = [
    "DENSITIES", "EGO_FEATURES", "ENV_IDS", "OUTCOMES", "REWARD_COMPONENTS", "SCENARIOS",
    "CutInEnv", "CutOutEnv", "RampEnv", "make",
]  # fmt: skip
