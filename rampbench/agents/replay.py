"""Replay buffers: proportional prioritized replay on a numpy sum tree, or uniform.

The sum tree keeps partial sums in a wide tree (root, blocks of 32 leaves, leaves).
Sampling finds all ``batch`` leaves at once and a priority update rewrites all touched
blocks at once, so neither has a per-sample Python loop (Schaul et al. 2016:
proportional variant, stratified sampling, importance weights ``(N P(i))^-β / max``,
new samples at the maximum priority).

Hierarchical agents give two TD errors per sample. :meth:`ReplayBuffer.update_td` turns
them into one priority with the paper's eqs. 5-6:

    δ_comb = λ |δ_upper| + (1 - λ) |δ_lower|,   λ = Δ_upper / (Δ_upper + Δ_lower)

where Δ is the change of that level's |δ| since it was last computed for this sample
(the first time, since 0); when both changes are 0, λ = 0.5.
"""

from __future__ import annotations

import math

import numpy as np
import torch


class SumTree:
    """Partial sums over ``capacity`` leaves: root -> blocks -> leaves.

    Leaves come in blocks of ``block`` (32); a batch needs a constant handful of numpy
    calls whatever the size: the block of every sample comes from one ``searchsorted``
    on the running sum of the block sums, its leaf from one ``cumsum`` over the gathered
    blocks; an update rewrites the leaves and then the sums of the touched blocks. (A
    binary tree needs one call per level, 17 levels at 100 k, and numpy's per-call
    overhead then dominates.)
    """

    def __init__(self, capacity: int, block: int = 32) -> None:
        self.k = int(block)
        self.n_blocks = max(1, math.ceil(capacity / self.k))
        self.size = self.n_blocks * self.k
        self.blocks = np.zeros(self.n_blocks)
        self.leaf = np.zeros(self.size)
        # Running sums inside a block come from one small matrix product (BLAS), which is
        # several times cheaper than numpy's cumsum along short rows; the last running
        # sum is the block total and is never compared, so it is left out.
        self._upper = np.triu(np.ones((self.k, self.k)))[:, :-1].copy()
        self._ones = np.ones(self.k)
        self._ones_cut = np.ones(self.k - 1)
        self._slices = np.zeros(0)  # 0 .. batch-1, kept between calls

    @property
    def total(self) -> float:
        return float(self.blocks.sum())

    @property
    def _grid(self) -> np.ndarray:
        """Row b = the leaves of block b (a view made on demand: a view kept as an
        attribute would stop being one in a copy of the tree — ``copy.deepcopy`` or a
        pickle copies it as an array of its own)."""
        return self.leaf.reshape(self.n_blocks, self.k)

    def update(self, index: np.ndarray, value: np.ndarray) -> None:
        """Set leaves ``index`` to ``value`` (duplicates: the last one wins)."""
        index = np.asarray(index, dtype=np.int64)
        self.leaf[index] = value
        block = index // self.k  # duplicates only rewrite the same sum
        self.blocks[block] = self._grid.take(block, axis=0) @ self._ones

    def find(self, mass: np.ndarray, running: np.ndarray | None = None) -> np.ndarray:
        """Leaf index holding each cumulative ``mass`` (all samples at once);
        ``running`` is ``cumsum(blocks)`` if the caller has it already."""
        mass = np.asarray(mass, dtype=float)
        if running is None:
            running = np.cumsum(self.blocks)
        block = np.searchsorted(running, mass, side="left")
        np.minimum(block, self.n_blocks - 1, out=block)
        within = mass - running[block] + self.blocks[block]
        cum = self._grid.take(block, axis=0) @ self._upper  # running sums of leaves 0..k-2
        j = (cum < within[:, None]) @ self._ones_cut  # leaves passed before the mass is reached
        return block * self.k + j.astype(np.int64)

    def stratified(self, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """One leaf from each of ``batch`` equal slices of the total mass, and the total."""
        running = np.cumsum(self.blocks)
        total = float(running[-1])
        if len(self._slices) != batch:
            self._slices = np.arange(batch, dtype=float)
        mass = (self._slices + rng.random(batch)) * (total / batch)
        return self.find(mass, running), total

    def leaves(self, index: np.ndarray) -> np.ndarray:
        return self.leaf[np.asarray(index, dtype=np.int64)]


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
            index, total = self.tree.stratified(batch, self.rng)
            np.minimum(index, self.size - 1, out=index)
            weights = (self.tree.leaf[index] * (self.size / total) + 1e-12) ** (-beta)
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
        """Eqs. 5-6 on TD errors and the previous absolute values."""
        current = np.abs(np.column_stack([td_upper, td_lower]))
        return ReplayBuffer._combine(current, np.column_stack([prev_upper, prev_lower]))

    @staticmethod
    def _combine(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Eqs. 5-6 on (batch, 2) arrays of |δ_upper|, |δ_lower| now and before."""
        change = np.abs(current - previous)
        denom = change @ np.ones(2)
        lam = np.divide(change[:, 0], denom, out=np.full(len(denom), 0.5), where=denom > 0)
        upper, lower = current[:, 0], current[:, 1]
        return lower + lam * (upper - lower)

    def update_td(
        self, index: np.ndarray, td_upper: np.ndarray, td_lower: np.ndarray
    ) -> np.ndarray:
        """Combine the two levels' TD errors (eqs. 5-6), set priorities, remember |δ|."""
        current = np.abs(np.column_stack([td_upper, td_lower]))
        combined = self._combine(current, self.prev_td[index])
        self.update_priorities(index, combined)
        self.prev_td[index] = current
        return combined

    # -- checkpoints --------------------------------------------------------------
    def state(self) -> dict:
        """Everything needed to continue exactly (only the filled part of the arrays).

        The arrays go out as tensors: ``torch.save`` writes a tensor's storage as it is
        but pickles a numpy array, which made a checkpoint of PER-HRL's full buffer
        (470 MB) take 11 s to write, against 1.7 s as tensors (results/bench.md).
        """
        n = self.size
        return {
            "data": {k: _snapshot(v[:n]) for k, v in self.data.items()},
            "prev_td": _snapshot(self.prev_td[:n]),
            "tree": _snapshot(self.tree.leaf) if self.tree is not None else None,
            "max_priority": self.max_priority,
            "pos": self.pos,
            "size": self.size,
            "rng": self.rng.bit_generator.state,
        }

    def restore(self, state: dict) -> None:
        n = state["size"]
        for k, v in state["data"].items():
            self.data[k][:n] = _array(v)
        self.prev_td[:n] = _array(state["prev_td"])
        if self.tree is not None and state["tree"] is not None:
            saved = _array(state["tree"])
            if len(saved) != len(self.tree.leaf):
                # checkpoints of the first release: a binary tree, leaves in its 2nd half
                saved = saved[len(saved) // 2 :][: len(self.tree.leaf)]
            self.tree.leaf[:] = 0.0
            self.tree.leaf[: len(saved)] = saved
            self.tree.blocks[:] = self.tree._grid.sum(axis=1)
        self.max_priority = state["max_priority"]
        self.pos, self.size = state["pos"], n
        self.rng.bit_generator.state = state["rng"]


def _snapshot(a: np.ndarray) -> torch.Tensor:
    """A copy of ``a`` as a tensor (sharing the copy's memory)."""
    return torch.from_numpy(a.copy())


def _array(v) -> np.ndarray:
    """A checkpoint's array: a tensor, or a numpy array (checkpoints before tensors)."""
    return v.numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
