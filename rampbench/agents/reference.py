"""The random reference: the floor every learned method must clear."""

from __future__ import annotations

from rampbench.agents.base import Method


class RandomMethod(Method):
    """Uniformly random hierarchical decisions, through the shared planner and PID."""

    name = "random"
    description = "uniform random {keep, change} x {danger, moderate, safe} decisions (floor)"

    def act(self, obs, deterministic: bool = True) -> int:
        return int(self.rng.integers(self.action_space.n))  # type: ignore[attr-defined]
