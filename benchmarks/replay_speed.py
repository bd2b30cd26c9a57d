"""Prioritized replay: sample + priority update, batch 64, 100 k transitions.

rampbench's vectorized numpy sum tree against (a) a classic per-sample-loop sum tree
(the design of the experimental PER buffer in Stable-Baselines3's repository: one
Python descent per sample, one Python propagation per update) and (b) TorchRL's
``PrioritizedReplayBuffer`` (C++ segment tree) when it can be imported. Median and
spread of repeated timings, side by side in one run.

    python benchmarks/replay_speed.py [--size 100000] [--batch 64] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from _common import emit, spread, time_it  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.agents.replay import ReplayBuffer


class LoopSumTree:
    """Per-sample Python sum tree (the reference design)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.tree = np.zeros(2 * capacity - 1)

    def update(self, idx: int, priority: float) -> None:
        node = idx + self.capacity - 1
        change = priority - self.tree[node]
        self.tree[node] = priority
        while node != 0:
            node = (node - 1) // 2
            self.tree[node] += change

    def get(self, s: float) -> int:
        node = 0
        while True:
            left = 2 * node + 1
            if left >= len(self.tree):
                return node - self.capacity + 1
            if s <= self.tree[left]:
                node = left
            else:
                s -= self.tree[left]
                node = left + 1

    def sample(self, batch: int, rng: np.random.Generator) -> list[int]:
        segment = self.tree[0] / batch
        return [self.get(rng.uniform(segment * i, segment * (i + 1))) for i in range(batch)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=100_000)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--inner", type=int, default=200)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    n, b = args.size, args.batch
    rng = np.random.default_rng(0)

    ours = ReplayBuffer(n, {"x": ((4,), "float32")}, prioritized=True, seed=0)
    for _ in range(n):
        ours.add(x=np.zeros(4, np.float32))
    ours.update_priorities(np.arange(n), rng.random(n))

    def ours_step():
        index, _, _ = ours.sample(b, 0.4)
        ours.update_td(index, rng.random(b), rng.random(b))

    loop = LoopSumTree(n)
    for i, p in enumerate(rng.random(n)):
        loop.update(i, p)

    def loop_step():
        index = loop.sample(b, rng)
        for i, p in zip(index, rng.random(b), strict=True):
            loop.update(i, p)

    results = {
        "rampbench (numpy, vectorized)": time_it(ours_step, args.repeats, args.inner),
        "per-sample loop sum tree": time_it(loop_step, args.repeats, args.inner // 4),
    }
    torchrl_note = ""
    try:
        import torch
        from tensordict import TensorDict
        from torchrl.data import LazyTensorStorage, PrioritizedReplayBuffer

        trl = PrioritizedReplayBuffer(
            alpha=0.6, beta=0.4, storage=LazyTensorStorage(n), batch_size=b
        )
        trl.extend(TensorDict({"x": torch.zeros(n, 4)}, batch_size=[n]))

        def trl_step():
            _, info = trl.sample(return_info=True)
            trl.update_priority(info["index"], torch.rand(b))

        results["TorchRL PrioritizedReplayBuffer"] = time_it(trl_step, args.repeats, args.inner)
    except Exception as exc:  # noqa: BLE001 - any import or runtime failure is reported
        torchrl_note = f"TorchRL not measured: {type(exc).__name__}: {str(exc)[:120]}"

    base = statistics.median(results["rampbench (numpy, vectorized)"])
    lines = [
        "## Prioritized replay (`benchmarks/replay_speed.py`)",
        "",
        f"sample + priority update of a batch of {b}, {n} transitions; µs per call,"
        f" median (min-max) of {args.repeats} repeats",
        "",
        "| buffer | µs per sample+update | rampbench speed-up |",
        "|---|---|---|",
    ]
    for name, values in results.items():
        lines.append(f"| {name} | {spread(values, 0)} | {statistics.median(values) / base:.1f}x |")
    if torchrl_note:
        lines += ["", torchrl_note]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
