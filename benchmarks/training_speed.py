"""Training-loop throughput: decisions/s with learning vs bare stepping, same scenario.

Bare: a random policy stepping the environment (nothing else). Training: a method's
``act`` + ``observe`` with learning from the first decisions on (``learning_starts``
small), its documented update-to-data ratio (``train_every``) unchanged. Both interleaved
``--repeats`` times; median, spread and the ratio.

    python benchmarks/training_speed.py [--methods per-hrl,robust-hrl,d3qn-ddpg,hids-drl]
        [--episodes 6] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.config import EnvSettings
from rampbench.evaluation import make_env, run_episode
from rampbench.training import build_method


def bare(scenario: str, episodes: int, seed: int) -> float:
    env = make_env(EnvSettings(scenario=scenario), "hierarchical")
    rng = np.random.default_rng(seed)
    n, t0 = 0, time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(int(rng.integers(6)))
            n += 1
            done = term or trunc
    return n / (time.perf_counter() - t0)


def training(method: str, scenario: str, episodes: int, seed: int) -> float:
    settings = EnvSettings(scenario=scenario)
    agent, info = build_method(method, settings, None, seed, {"learning_starts": 64})
    env = make_env(EnvSettings(**info["env"]), agent.action_mode)
    run_episode(env, agent, seed + 999, deterministic=False, learn=True)  # fill to start
    n, t0 = 0, time.perf_counter()
    for ep in range(episodes):
        row, _ = run_episode(env, agent, seed + ep, deterministic=False, learn=True)
        n += int(row["decisions"])
    return n / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--methods", default="per-hrl,robust-hrl,d3qn-ddpg,hids-drl")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    methods = args.methods.split(",")
    lines = [
        "## Training loop vs bare stepping (`benchmarks/training_speed.py`)",
        "",
        f"{args.episodes} episodes x {args.repeats} repeats per method, medium density,"
        " learning from the first decisions on at each method's documented update-to-data"
        " ratio; decisions/s, median (min-max); learning = what a decision of the"
        " training loop costs above bare stepping (acting, features, replay, updates)",
        "",
        "| method | scenario | bare stepping | training loop | ratio | learning ms / decision |",
        "|---|---|---|---|---|---|",
    ]
    for method in methods:
        for scenario in ("cut-in", "cut-out"):
            b, t, r, cost = [], [], [], []
            for rep in range(args.repeats):
                b.append(bare(scenario, args.episodes, 100 * rep))
                t.append(training(method, scenario, args.episodes, 100 * rep))
                r.append(t[-1] / b[-1])
                cost.append(1e3 * (1.0 / t[-1] - 1.0 / b[-1]))
            lines.append(
                f"| {method} | {scenario} | {spread(b)} | {spread(t)} | {spread(r, 2)} "
                f"| {spread(cost)} |"
            )
            print(lines[-1], flush=True)
    emit(lines, args.out)


if __name__ == "__main__":
    main()
