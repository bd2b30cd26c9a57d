"""Job-grid scaling: the same small training grid on 1 and on 2 local workers.

Eight short training jobs (PER-HRL and D3QN-DDPG, both scenarios, two seeds; N
episodes each plus their greedy evaluation, for each N given) run through
``rampbench.backends.run_local`` into fresh folders; aggregate episodes per second
(training + evaluation episodes over wall time) with 1 and with 2 workers, and the
speed-up.

    python benchmarks/grid_workers.py [--episodes 4,30] [--repeats 1] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from _common import emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.backends import run_local
from rampbench.jobs import TrainJob


def grid(episodes: int) -> list[TrainJob]:
    return [
        TrainJob(scenario, method, "", seed, episodes, 2, "smoke")
        for method in ("per-hrl", "d3qn-ddpg")
        for scenario in ("cut-in", "cut-out")
        for seed in (0, 1)
    ]


def episodes_per_second(workers: int, episodes: int) -> float:
    jobs = grid(episodes)
    with tempfile.TemporaryDirectory(prefix="rampbench-grid-") as root:
        t0 = time.perf_counter()
        results = run_local(jobs, Path(root), workers=workers)
        wall = time.perf_counter() - t0
    failed = [r for r in results if not r.ok]
    if failed:
        raise RuntimeError(f"{failed[0].job.label()}: {failed[0].message}")
    return sum(j.episodes + j.eval_episodes for j in jobs) / wall


def _python_loop(n: int = 12_000_000) -> float:
    """Seconds for a pure-Python loop: CPU work with almost no memory traffic."""
    t0 = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i
    return time.perf_counter() - t0


def _random_gather(megabytes: float = 30.0) -> float:
    """Seconds for random reads over an array larger than a core's L2 cache."""
    import numpy as np

    rng = np.random.default_rng(0)
    data = rng.random(int(megabytes * 1e6 / 8))
    index = rng.integers(0, len(data), 1_000_000)
    t0 = time.perf_counter()
    for _ in range(200):
        data[index].sum()
    return time.perf_counter() - t0


def machine_ceiling(work=_python_loop) -> float:
    """What 2 processes gain over 1 on this machine for ``work``: it alone, then two
    copies at once. On a shared host this varies from run to run, so it is measured
    next to the grid."""
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn")) as pool:
        list(pool.map(time.sleep, [0.1, 0.1]))  # both workers started
        alone = min(pool.submit(work).result() for _ in range(2))
        both = [f.result() for f in [pool.submit(work), pool.submit(work)]]
    return 2 * alone / max(both)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", default="4,30", help="training episodes per job, a list")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    sizes = [int(e) for e in args.episodes.split(",")]
    lines = [
        "## Job grid: 1 vs 2 local workers (`benchmarks/grid_workers.py`)",
        "",
        f"{len(grid(sizes[0]))} training jobs (PER-HRL and D3QN-DDPG, both scenarios, two"
        f" seeds), each N training + 2 evaluation episodes, {os.cpu_count()} cores; aggregate"
        f" episodes/s, median (min-max) of {args.repeats} repeats. Every job starts its"
        " environment and networks afresh, and a spawned worker imports torch and"
        " highway-env once, so short jobs show that fixed cost.",
        "",
        "The machine's ceilings are the speed-ups of two copies of a task over one, measured"
        " just before and just after each grid run: a pure-Python loop (CPU only) and random"
        " reads over 30 MB (beyond a core's L2 cache, so the cores share the memory path).",
        "",
        "| N training episodes per job | 1 worker | 2 workers | speed-up |"
        " ceiling, CPU only | ceiling, memory-bound |",
        "|---|---|---|---|---|---|",
    ]
    for episodes in sizes:
        one, two, ratio, cpu, memory = [], [], [], [], []
        for _ in range(args.repeats):
            cpu.append(machine_ceiling(_python_loop))
            memory.append(machine_ceiling(_random_gather))
            one.append(episodes_per_second(1, episodes))
            two.append(episodes_per_second(2, episodes))
            ratio.append(two[-1] / one[-1])
            cpu.append(machine_ceiling(_python_loop))
            memory.append(machine_ceiling(_random_gather))
        lines.append(
            f"| {episodes} | {spread(one, 2)} | {spread(two, 2)} | {spread(ratio, 2)} |"
            f" {spread(cpu, 2)} | {spread(memory, 2)} |"
        )
        print(lines[-1], flush=True)
    emit(lines, args.out)


if __name__ == "__main__":
    main()
