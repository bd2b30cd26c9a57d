"""What a method's learning must cost at least: the matrix products of its training loop.

For each method, a training loop runs (as in ``training_speed.py``: timed once every
level learns, at its documented update-to-data ratio) under torch's FlopCounterMode,
which counts the floating-point operations of every matrix product (forward and
backward: ``mm``, ``addmm``, ``bmm``, linear layers; not the kernels of ``nn.LSTM``,
so a method with one has a floor below its true one). The products' time at this
machine's single-thread float32 rate (a 64 x 256 @ 256 x 1024 product, the largest
shape here, measured in the same run) is the floor of its learning cost per decision;
the measured cost above bare stepping stands beside it. A method whose floor alone is
close to another's whole cost cannot get below it without fewer products (a smaller
network, batch or update ratio): the last column is each floor over PER-HRL's whole
learning cost in the same run.

    python benchmarks/learning_floor.py [--methods per-hrl,robust-hrl,d3qn-ddpg,hids-drl]
        [--episodes 3] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time

import torch
from _common import emit, reference_method, spread  # benchmarks run as scripts
from torch.utils.flop_counter import FlopCounterMode
from training_speed import bare, learning_agent

from rampbench.evaluation import run_episode


def product_rate(repeats: int = 5) -> list[float]:
    """GFLOP/s of a 64 x 256 @ 256 x 1024 float32 product on one thread."""
    torch.set_num_threads(1)
    a, w, b = torch.randn(64, 256), torch.randn(1024, 256), torch.randn(1024)
    flops = 2 * 64 * 256 * 1024
    rates = []
    for _ in range(repeats):
        for _ in range(20):
            torch.addmm(b, a, w.t())
        t0 = time.perf_counter()
        for _ in range(200):
            torch.addmm(b, a, w.t())
        rates.append(flops * 200 / (time.perf_counter() - t0) / 1e9)
    return rates


def learning(method: str, scenario: str, episodes: int, seed: int) -> tuple[float, float]:
    """(products in GFLOP per decision, learning ms per decision above bare stepping) of
    the training loop once every level learns."""
    agent, env = learning_agent(method, scenario, seed)
    n, t0 = 0, time.perf_counter()
    for ep in range(episodes):  # timed without the counter (it slows every operation)
        row, _ = run_episode(env, agent, seed + ep, deterministic=False, learn=True)
        n += int(row["decisions"])
    cost = 1e3 * ((time.perf_counter() - t0) / n - 1.0 / bare(scenario, episodes, seed))
    counted, flops = 0, 0
    for ep in range(episodes):
        with FlopCounterMode(display=False) as counter:
            row, _ = run_episode(env, agent, seed + 100 + ep, deterministic=False, learn=True)
        counted += int(row["decisions"])
        flops += counter.get_total_flops()
    return flops / counted / 1e9, cost


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--methods", default="per-hrl,robust-hrl,d3qn-ddpg,hids-drl")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--scenario", default="cut-in")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    methods = args.methods.split(",")
    reference = reference_method(methods)
    rates = product_rate()
    rate = sorted(rates)[len(rates) // 2]
    lines = [
        "## Learning floor: the matrix products of each training loop"
        " (`benchmarks/learning_floor.py`)",
        "",
        f"{args.scenario}, medium density, {args.episodes} episodes per measurement, timed"
        " once every level learns (learning_starts 64), each method's documented"
        " update-to-data ratio; products counted by torch's FlopCounterMode (forward and"
        " backward; nn.LSTM's own kernels are not counted); their time at this machine's"
        f" float32 product rate, {spread(rates)} GFLOP/s on one thread (64 x 256 @"
        " 256 x 1024); learning = the measured cost above bare stepping",
        "",
        "| method | products, MFLOP / decision | their time, ms / decision (the floor)"
        f" | learning, ms / decision | floor / learning | floor / {reference}'s learning |",
        "|---|---|---|---|---|---|",
    ]
    measured = {m: learning(m, args.scenario, args.episodes, 0) for m in methods}
    for method, (gflop, cost) in measured.items():
        floor = 1e3 * gflop / rate
        reference_cost = measured[reference][1]
        lines.append(
            f"| {method} | {1e3 * gflop:.0f} | {floor:.1f} | {cost:.1f} | {floor / cost:.2f} "
            f"| {floor / reference_cost:.2f} |"
        )
        print(lines[-1], flush=True)
    emit(lines, args.out)


if __name__ == "__main__":
    main()
