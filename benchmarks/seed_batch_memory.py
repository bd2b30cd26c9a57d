"""Memory of a seed batch: S learners of one method with full replay buffers, stacked
and updating, in one process — the peak resident set, against the 8 GiB a batch of 10
PER-HRL seeds must fit in.

Each learner's buffers are filled to capacity with made-up transitions (every array
written, so every page is resident), priorities set, the batch built and a few updates
run; the peak resident set (``getrusage``) is reported beside the buffers' own bytes.

    python benchmarks/seed_batch_memory.py [--method per-hrl] [--seeds 10] [--out F]
"""

from __future__ import annotations

import argparse
import resource

import numpy as np
from _common import emit  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.agents.base import get_method
from rampbench.agents.replay import ReplayBuffer
from rampbench.config import EnvSettings
from rampbench.training import build_method


def fill(buffer: ReplayBuffer, rng: np.random.Generator) -> None:
    """Every slot written, as ``add`` would leave it after ``capacity`` transitions."""
    for column in buffer.data.values():
        if column.dtype == np.int64:
            column[:] = rng.integers(0, 2, size=column.shape)
        else:
            column[:] = rng.random(size=column.shape, dtype=np.float32)
    buffer.size, buffer.pos = buffer.capacity, 0
    if buffer.tree is not None:
        buffer.tree.update(np.arange(buffer.capacity), rng.random(buffer.capacity) + 0.1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="per-hrl")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    env = EnvSettings(scenario="cut-in")
    agents = [build_method(args.method, env, None, s)[0] for s in range(args.seeds)]
    buffer_bytes = 0
    for agent in agents:
        for buffer in (v for v in vars(agent).values() if isinstance(v, ReplayBuffer)):
            fill(buffer, rng)
            buffer_bytes += sum(c.nbytes for c in buffer.data.values())
            buffer_bytes += buffer.prev_td.nbytes
    batch = get_method(args.method).batched(agents)
    for _ in range(args.updates):
        batch.learn(list(range(args.seeds)))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    gib = 2.0**30
    emit([
        f"## Seed batch memory: {args.method}, {args.seeds} seeds with full replay buffers"
        " (`benchmarks/seed_batch_memory.py`)",
        "",
        "Each learner's buffers filled to capacity, the batch built and "
        f"{args.updates} updates run, in one process; peak resident set (getrusage).",
        "",
        "| seeds | buffer capacity | buffers GiB | peak resident GiB | limit GiB |",
        "|---|---|---|---|---|",
        f"| {args.seeds} | {agents[0].config['buffer_size']} | {buffer_bytes / gib:.2f} |"
        f" {peak / gib:.2f} | 8 |",
        "",
    ], args.out)  # fmt: skip


if __name__ == "__main__":
    main()
