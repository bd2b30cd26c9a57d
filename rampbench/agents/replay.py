"""Replay buffers: proportional prioritized replay on a numpy sum tree, or uniform.

The sum tree is an array of ``2 * capacity`` partial sums (capacity a power of two, leaf
``i`` at ``capacity + i``). Sampling descends all ``batch`` paths level by level at once
and a priority update rewrites all touched parents level by level, so neither has a
per-sample Python loop (Schaul et al. 2016: proportional variant, stratified sampling,
importance weights ``(N P(i))^-β / max``, new samples at the maximum priority).

Hierarchical agents give two TD errors per sample. :meth:`ReplayBuffer.update_td` turns
them into one priority with the paper's eqs. 5-6:

    δ_comb = λ |δ_upper| + (1 - λ) |δ_lower|,   λ = Δ_upper / (Δ_upper + Δ_lower)

where Δ is the change of that level's |δ| since it was last computed for this sample
(the first time, since 0); when both changes are 0, λ = 0.5.
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """Partial sums over ``capacity`` leaves (rounded up to a power of two)."""

    def __init__(self, capacity: int) -> None:
        self.size = 1 << max(0, int(capacity - 1).bit_length())
        self.tree = np.zeros(2 * self.size)
        self.depth = self.size.bit_length() - 1

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def update(self, index: np.ndarray, value: np.ndarray) -> None:
        """Set leaves ``index`` to ``value`` (duplicates: the last one wins)."""
        node = np.asarray(index, dtype=np.int64) + self.size
        self.tree[node] = value
        for _ in range(self.depth):
            node = np.unique(node >> 1)
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf index holding each cumulative ``mass`` (all paths descended together)."""
        node = np.ones(len(mass), dtype=np.int64)
        mass = np.array(mass, dtype=float)
        for _ in range(self.depth):
            left = 2 * node
            go_right = mass > self.tree[left]
            mass = mass - self.tree[left] * go_right
            node = left + go_right
        return node - self.size

    def leaves(self, index: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(index, dtype=np.int64) + self.size]


class ReplayBuffer:
    """Fixed-capacity transitions as numpy arrays; prioritized or uniform sampling.

    ``fields`` maps each stored array name to (per-item shape, dtype).
    """

    def __init__(
        self,
        capacity: int,
        fields: dict[str, tuple[tuple[int, ...], str]],
        prioritized: bool = True,
        alpha: float = 0.6,
        epsilon: float = 1e-3,
        seed: int = 0,
    ) -> None:
        self.capacity = int(capacity)
        self.data = {
            k: np.zeros((self.capacity, *shape), dtype=dt) for k, (shape, dt) in fields.items()
        }
        self.prioritized = prioritized
        self.alpha = alpha
        self.epsilon = epsilon
        self.tree = SumTree(self.capacity) if prioritized else None
        self.max_priority = 1.0
        self.prev_td = np.zeros((self.capacity, 2))  # last |δ_upper|, |δ_lower| per sample
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, **item) -> None:
        i = self.pos
        for k, v in item.items():
            self.data[k][i] = v
        self.prev_td[i] = 0.0
        if self.tree is not None:
            self.tree.update(np.array([i]), np.array([self.max_priority]))
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch: int, beta: float = 0.4) -> tuple[np.ndarray, np.ndarray, dict]:
        """(indices, importance weights, batch arrays)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        if self.tree is None:
            index = self.rng.integers(0, self.size, size=batch)
            weights = np.ones(batch)
        else:
            total = self.tree.total
            bounds = np.linspace(0.0, total, batch + 1)
            mass = self.rng.uniform(bounds[:-1], bounds[1:])
            index = np.minimum(self.tree.find(mass), self.size - 1)
            p = self.tree.leaves(index) / total
            weights = (self.size * np.maximum(p, 1e-12)) ** (-beta)
            weights /= weights.max()
        return index, weights, {k: v[index] for k, v in self.data.items()}

    def update_priorities(self, index: np.ndarray, td: np.ndarray) -> None:
        """Set priorities from one |TD error| per sample."""
        if self.tree is None:
            return
        priority = (np.abs(td) + self.epsilon) ** self.alpha
        self.tree.update(index, priority)
        self.max_priority = max(self.max_priority, float(priority.max()))

    @staticmethod
    def combined_td(
        td_upper: np.ndarray, td_lower: np.ndarray, prev_upper: np.ndarray, prev_lower: np.ndarray
    ) -> np.ndarray:
        """Eqs. 5-6 on absolute TD errors and their previous values."""
        du = np.abs(np.abs(td_upper) - prev_upper)
        dl = np.abs(np.abs(td_lower) - prev_lower)
        denom = du + dl
        lam = np.divide(du, denom, out=np.full_like(denom, 0.5, dtype=float), where=denom > 0)
        return lam * np.abs(td_upper) + (1.0 - lam) * np.abs(td_lower)

    def update_td(
        self, index: np.ndarray, td_upper: np.ndarray, td_lower: np.ndarray
    ) -> np.ndarray:
        """Combine the two levels' TD errors (eqs. 5-6), set priorities, remember |δ|."""
        prev = self.prev_td[index]
        combined = self.combined_td(td_upper, td_lower, prev[:, 0], prev[:, 1])
        self.update_priorities(index, combined)
        self.prev_td[index, 0] = np.abs(td_upper)
        self.prev_td[index, 1] = np.abs(td_lower)
        return combined

    # -- checkpoints --------------------------------------------------------------
    def state(self) -> dict:
        """Everything needed to continue exactly (only the filled part of the arrays)."""
        n = self.size
        return {
            "data": {k: v[:n].copy() for k, v in self.data.items()},
            "prev_td": self.prev_td[:n].copy(),
            "tree": self.tree.tree.copy() if self.tree is not None else None,
            "max_priority": self.max_priority,
            "pos": self.pos,
            "size": self.size,
            "rng": self.rng.bit_generator.state,
        }

    def restore(self, state: dict) -> None:
        n = state["size"]
        for k, v in state["data"].items():
            self.data[k][:n] = v
        self.prev_td[:n] = state["prev_td"]
        if self.tree is not None and state["tree"] is not None:
            self.tree.tree[:] = state["tree"]
        self.max_priority = state["max_priority"]
        self.pos, self.size = state["pos"], n
        self.rng.bit_generator.state = state["rng"]
