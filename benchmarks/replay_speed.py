"""Prioritized replay: sample + priority update, batch 64, 100 k transitions.

rampbench's vectorized numpy sum tree against (a) a classic per-sample-loop sum tree
(the design of the experimental PER buffer in Stable-Baselines3's repository: one
Python descent per sample, one Python propagation per update) and (b) TorchRL's
``PrioritizedReplayBuffer`` (C++ segment tree) when it can be imported. Both
rampbench and the loop buffer do the same work per call: stratified sampling,
importance weights, gathering the batch (16 floats, an action, a reward) and setting
(|δ| + ε)^α. A third row adds PER-HRL's combined two-level TD error (eqs. 5-6). Median
and spread of repeated timings, side by side in one run.

A second section times a checkpoint of a full PER-HRL buffer (50 000 transitions, s and
s' as 4 frames of 293 features): writing (``torch_save``, as training does) and loading
the buffer's state, its arrays as tensors (what ``ReplayBuffer.state`` gives) against the
same arrays as numpy arrays (what it gave before, which ``torch.save`` pickles).

    python benchmarks/replay_speed.py [--size 100000] [--batch 64] [--checkpoint-repeats 3]
        [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import emit, spread, time_it  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.agents.common import torch_save
from rampbench.agents.replay import ReplayBuffer

PER_HRL_FRAMES = (4, 293)  # PER-HRL's history: 4 decisions of 293 features


class LoopSumTree:
    """Per-sample Python sum tree: one descent per sample, one propagation per update."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.nodes = np.zeros(2 * capacity - 1)

    @property
    def total(self) -> float:
        return self.nodes[0].item()

    def update(self, leaf: int, value: float) -> None:
        node = leaf + self.capacity - 1
        change = value - self.nodes[node]
        self.nodes[node] = value
        parent = (node - 1) // 2
        while parent >= 0:
            self.nodes[parent] += change
            parent = (parent - 1) // 2

    def get(self, mass: float) -> tuple[int, float]:
        node = 0
        while 2 * node + 1 < len(self.nodes):
            left = 2 * node + 1
            if mass <= self.nodes[left]:
                node = left
            else:
                mass -= self.nodes[left]
                node = left + 1
        return node - self.capacity + 1, self.nodes[node].item()


class LoopPrioritizedReplay:
    """The experimental PER buffer of Stable-Baselines3's repository, reduced to the
    replay work: stratified sampling with one tree descent per sample, vectorized
    importance weights and batch gather, then one Python priority update per sample."""

    def __init__(self, data: dict[str, np.ndarray], alpha: float = 0.6) -> None:
        self.data = data
        self.size = len(next(iter(data.values())))
        self.tree = LoopSumTree(self.size)
        self.alpha, self.epsilon, self.max_priority = alpha, 1e-3, 1.0

    def sample(self, batch: int, beta: float, rng: np.random.Generator):
        index = np.zeros(batch, dtype=np.int64)
        priorities = np.zeros(batch)
        segment = self.tree.total / batch
        for i in range(batch):
            index[i], priorities[i] = self.tree.get(rng.uniform(segment * i, segment * (i + 1)))
        weights = (self.size * priorities / self.tree.total) ** -beta
        weights = weights / weights.max()
        return index, weights, {k: v[index] for k, v in self.data.items()}

    def update_priorities(self, index: np.ndarray, td: np.ndarray) -> None:
        for i, delta in zip(index, td, strict=True):
            priority = (abs(delta) + self.epsilon) ** self.alpha
            self.tree.update(int(i), priority)
            self.max_priority = max(self.max_priority, priority)


def checkpoint_section(capacity: int, repeats: int) -> list[str]:
    """Write and load times of a full PER-HRL-shaped buffer's state, as tensors and as
    numpy arrays."""
    import torch

    fields = {"seq": (PER_HRL_FRAMES, "float32"), "next_seq": (PER_HRL_FRAMES, "float32"),
              "upper": ((), "int64"), "lower": ((), "int64"), "reward": ((), "float32"),
              "done": ((), "float32"), "next_change_ok": ((), "float32")}  # fmt: skip
    buffer = ReplayBuffer(capacity, fields, prioritized=True, seed=0)
    rng = np.random.default_rng(0)
    for array in buffer.data.values():
        array[:] = rng.random(array.shape).astype(array.dtype)
    buffer.size = capacity
    tensors = buffer.state()
    as_numpy = {**tensors, "data": {k: v.numpy() for k, v in tensors["data"].items()},
                "prev_td": tensors["prev_td"].numpy(), "tree": tensors["tree"].numpy()}  # fmt: skip
    megabytes = sum(a.nbytes for a in buffer.data.values()) / 1e6
    lines = [
        "## Checkpoint of a full PER-HRL replay buffer (`benchmarks/replay_speed.py`)",
        "",
        f"{capacity} transitions, s and s' as {PER_HRL_FRAMES[0]} x {PER_HRL_FRAMES[1]}"
        f" float32 ({megabytes:.0f} MB of arrays); seconds, median (min-max) of {repeats};"
        " a paper-profile run writes 30 checkpoints",
        "",
        "| the buffer's arrays | write s | load s | file MB |",
        "|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "checkpoint.pt"
        states = {"as tensors (ours)": tensors, "as numpy arrays (before)": as_numpy}
        for label, state in states.items():
            writes, loads = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                torch_save({"replay": state}, path)
                writes.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                torch.load(path, map_location="cpu", weights_only=False)
                loads.append(time.perf_counter() - t0)
            size = path.stat().st_size / 1e6
            lines.append(f"| {label} | {spread(writes, 2)} | {spread(loads, 2)} | {size:.0f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=100_000)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--inner", type=int, default=200)
    parser.add_argument("--checkpoint-repeats", type=int, default=3)
    parser.add_argument("--checkpoint-size", type=int, default=50_000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    n, b = args.size, args.batch
    rng = np.random.default_rng(0)

    fields = {"obs": ((16,), "float32"), "action": ((), "int64"), "reward": ((), "float32")}
    ours = ReplayBuffer(n, fields, prioritized=True, seed=0)
    for name, (shape, dtype) in fields.items():
        ours.data[name][:] = rng.random((n, *shape)).astype(dtype)
    ours.size = n
    ours.update_priorities(np.arange(n), rng.random(n))

    def ours_step():
        index, _, _ = ours.sample(b, 0.4)
        ours.update_priorities(index, rng.random(b))

    def ours_two_level_step():
        index, _, _ = ours.sample(b, 0.4)
        ours.update_td(index, rng.random(b), rng.random(b))

    loop = LoopPrioritizedReplay({k: v.copy() for k, v in ours.data.items()})
    for i, p in enumerate(rng.random(n)):
        loop.tree.update(i, p)

    def loop_step():
        index, _, _ = loop.sample(b, 0.4, rng)
        loop.update_priorities(index, rng.random(b))

    results = {
        "rampbench (numpy, vectorized)": time_it(ours_step, args.repeats, args.inner),
        "per-sample loop sum tree": time_it(loop_step, args.repeats, args.inner // 4),
        "rampbench, two-level TD (eqs. 5-6)": time_it(
            ours_two_level_step, args.repeats, args.inner
        ),
    }
    torchrl_note, versions = "", f"numpy {np.__version__}"
    try:
        import torch
        import torchrl
        from tensordict import TensorDict
        from torchrl.data import LazyTensorStorage, PrioritizedReplayBuffer

        torch.set_num_threads(1)  # as in rampbench's training processes
        trl = PrioritizedReplayBuffer(
            alpha=0.6, beta=0.4, eps=1e-3, storage=LazyTensorStorage(n), batch_size=b
        )
        trl.extend(TensorDict({k: torch.from_numpy(v) for k, v in ours.data.items()},
                              batch_size=[n]))  # fmt: skip
        trl.update_priority(torch.arange(n), torch.rand(n))

        def trl_step():
            _, info = trl.sample(return_info=True)
            trl.update_priority(info["index"], torch.rand(b))

        results["TorchRL PrioritizedReplayBuffer"] = time_it(trl_step, args.repeats, args.inner)
        versions += f", torch {torch.__version__}, torchrl {torchrl.__version__}"
    except Exception as exc:  # noqa: BLE001 - any import or runtime failure is reported
        torchrl_note = (
            f"TorchRL not measured ({type(exc).__name__}: {str(exc)[:120]}). TorchRL's C++"
            " extension does not load against the pinned torch 2.13.0: `make bench-env`"
            " builds a bench-only environment (.venv-bench) with the torch it was built for."
        )

    loop_median = statistics.median(results["per-sample loop sum tree"])
    lines = [
        "## Prioritized replay (`benchmarks/replay_speed.py`)",
        "",
        f"sample + priority update of a batch of {b}, {n} transitions; µs per call,"
        f" median (min-max) of {args.repeats} repeats; {versions}, one process",
        "",
        "| buffer | µs per sample+update | loop tree time / this time |",
        "|---|---|---|",
    ]
    for name, values in results.items():
        speedup = loop_median / statistics.median(values)
        lines.append(f"| {name} | {spread(values, 0)} | {speedup:.1f}x |")
    if torchrl_note:
        lines += ["", torchrl_note]
    emit(lines, args.out)
    emit(checkpoint_section(args.checkpoint_size, args.checkpoint_repeats), args.out)


if __name__ == "__main__":
    main()
