"""Job-grid scaling: the same small training grid on 1 and on 2 local workers.

Eight short training jobs (PER-HRL and D3QN-DDPG, both scenarios, two seeds; a few
episodes each plus their greedy evaluation) run through ``rampbench.jobs.run_local``
into fresh folders; aggregate episodes per second (training + evaluation episodes over
wall time) with 1 and with 2 workers, and the speed-up.

    python benchmarks/grid_workers.py [--episodes 4] [--repeats 2] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from _common import emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.jobs import TrainJob, run_local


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    one, two, ratio = [], [], []
    for _ in range(args.repeats):
        one.append(episodes_per_second(1, args.episodes))
        two.append(episodes_per_second(2, args.episodes))
        ratio.append(two[-1] / one[-1])
    lines = [
        "## Job grid: 1 vs 2 local workers (`benchmarks/grid_workers.py`)",
        "",
        f"{len(grid(args.episodes))} training jobs x ({args.episodes} training + 2 evaluation"
        f" episodes), {os.cpu_count()} cores; aggregate episodes/s, median (min-max) of"
        f" {args.repeats} repeats",
        "",
        "| 1 worker | 2 workers | speed-up |",
        "|---|---|---|",
        f"| {spread(one, 2)} | {spread(two, 2)} | {spread(ratio, 2)} |",
    ]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
