"""Ramp scenarios on highway-env, registered as gymnasium environments."""

import gymnasium as gym

from rampbench.scenarios.ramp_env import (
    EGO_FEATURES,
    OUTCOMES,
    REWARD_COMPONENTS,
    CutInEnv,
    CutOutEnv,
    RampEnv,
)
from rampbench.scenarios.traffic import DENSITIES

ENV_IDS = {"cut-in": "rampbench/CutIn-v0", "cut-out": "rampbench/CutOut-v0"}
SCENARIOS = tuple(ENV_IDS)

for _name, _cls in (("CutIn-v0", CutInEnv), ("CutOut-v0", CutOutEnv)):
    if f"rampbench/{_name}" not in gym.registry:
        gym.register(id=f"rampbench/{_name}", entry_point=f"{_cls.__module__}:{_cls.__name__}")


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
