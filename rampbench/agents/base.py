"""The one interface every method implements, and the registry of methods.

Methods register through the entry-point group ``rampbench.methods`` (see
``pyproject.toml``); the core never imports a method package by name, so a user's own
package adds a method the same way::

    [project.entry-points."rampbench.methods"]
    my-method = "my_package.module:MyMethod"
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from rampbench.scenarios.observation import EGO_FEATURES

ENTRY_POINT_GROUP = "rampbench.methods"
EGO = {name: i for i, name in enumerate(EGO_FEATURES)}


class Method(ABC):
    """A driving policy for the ramp scenarios.

    ``action_mode`` says which action space the method speaks: ``"hierarchical"``
    (Discrete(6): {lane keep, lane change} x {danger, moderate, safe}, through the shared
    planner) or ``"command"`` (Box: lane change flag, lookahead [m], target speed [m/s]).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    action_mode: ClassVar[str] = "hierarchical"
    trainable: ClassVar[bool] = False
    # a privileged reference: the episode loop hands it the environment itself
    # (:meth:`bind`), the explicit channel to what no observation carries
    privileged: ClassVar[bool] = False
    # the method's seed-batched learner (``rampbench.seed_batch``): a class taking S
    # learners of one configuration, with ``act``, ``learn`` and ``sync``; None: its
    # seeds train one after the other. A batched method's learners have ``remember``
    # (store a transition; whether an update is due), which ``observe`` is made of.
    batched: ClassVar[Any] = None

    def __init__(
        self,
        observation_space: gym.spaces.Space,
        action_space: gym.spaces.Space,
        config: dict | None = None,
        seed: int = 0,
    ) -> None:
        self.observation_space = observation_space
        self.action_space = action_space
        self.config = self.default_config()
        if config:
            unknown = set(config) - set(self.config)
            if unknown:
                raise ValueError(f"{self.name}: unknown config keys {sorted(unknown)}")
            self.config.update(config)
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    @classmethod
    def default_config(cls) -> dict:
        """Hyperparameters and their defaults."""
        return {}

    def bind(self, env) -> None:
        """Called with the environment after each reset, for privileged methods only."""

    def reset(self) -> None:
        """Called at the start of every episode (clear per-episode memory)."""

    def schedule(self, episode: int, total: int) -> None:
        """Called by the training loop before training episode ``episode`` of ``total``
        (exploration and other annealed quantities)."""

    @abstractmethod
    def act(self, obs: dict[str, np.ndarray], deterministic: bool = True) -> Any:
        """The action for one decision step."""

    def value_estimates(self) -> dict[str, float] | None:
        """The method's own value estimates for the action of its last greedy
        :meth:`act` (one entry per learned value, e.g. ``{"upper": Q, "lower": Q}``, the
        same names at every decision, each an estimate of the discounted eq.-7 return),
        or None when it has none; read by ``rampbench diagnose``."""
        return None

    def actor_output(self) -> float | None:
        """The continuous level's output of the last greedy :meth:`act`, in its actor's
        [-1, 1] scale (None for a method without one); evaluation records its range per
        episode, so that an actor pinned at a bound is seen (``rampbench diagnose``, the
        tables)."""
        return None

    def attention(self) -> np.ndarray | None:
        """How much the last greedy :meth:`act` attended to each row of
        ``obs["vehicles"]`` (weights summing to at most 1, mean over heads), or None
        for a method without attention; drawn by ``rampbench render``."""
        return None

    def observe(
        self,
        obs: dict[str, np.ndarray],
        action: Any,
        reward: float,
        next_obs: dict[str, np.ndarray],
        terminated: bool,
        truncated: bool,
        info: dict,
    ) -> dict[str, float]:
        """One transition, for learning methods; returns training statistics."""
        return {}

    def save(self, path: str | Path) -> None:
        """Write the policy to ``path`` (methods without parameters write nothing)."""

    def load(self, path: str | Path) -> None:
        """Read the policy written by :meth:`save`."""

    def checkpoint_state(self) -> dict:
        """Everything needed to resume training exactly (weights, optimizers, replay,
        counters, random states)."""
        return {"rng": self.rng.bit_generator.state}

    def restore_checkpoint(self, state: dict) -> None:
        """Undo :meth:`checkpoint_state`."""
        self.rng.bit_generator.state = state["rng"]


def available_methods() -> dict[str, type[Method]]:
    """Every registered method, by its CLI name."""
    methods: dict[str, type[Method]] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        cls = ep.load()
        if not (isinstance(cls, type) and issubclass(cls, Method)):
            raise TypeError(f"entry point {ep.name!r} is not a rampbench Method")
        methods[ep.name] = cls
    return dict(sorted(methods.items()))


def get_method(name: str) -> type[Method]:
    methods = available_methods()
    if name not in methods:
        raise KeyError(f"unknown method {name!r}; choose from {', '.join(methods)}")
    return methods[name]
