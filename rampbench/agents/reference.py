"""The random reference: the floor every learned method must clear."""

from __future__ import annotations

import numpy as np

from rampbench.agents.base import Method


class RandomMethod(Method):
    """Uniformly random hierarchical decisions among the feasible ones (the scenario's
    ``action_mask``), through the shared planner and PID."""

    name = "random"
    description = "uniform random feasible {keep, change} x {danger, moderate, safe} (floor)"

    def act(self, obs, deterministic: bool = True) -> int:
        mask = obs.get("action_mask")
        if mask is None:  # an observation without masks: every action
            return int(self.rng.integers(self.action_space.n))  # type: ignore[attr-defined]
        return int(self.rng.choice(np.flatnonzero(np.asarray(mask) > 0.5)))
