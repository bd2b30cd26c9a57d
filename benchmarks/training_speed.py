"""Training-loop throughput: decisions/s with learning vs bare stepping, same scenario.

Bare: a random policy stepping the environment (nothing else). Training: a method's
``act`` + ``observe``, timed once it learns (``learning_starts`` small, and warm-up
episodes until its first update: a level may wait for longer, as D3QN-DDPG's upper level
does for a batch of segments), its documented update-to-data ratio (``train_every``)
unchanged and reported as measured. Each of the ``--repeats`` measures every method and
scenario once, in turn, so a drift of the machine's speed reaches them alike; median,
spread, and each method's learning cost over PER-HRL's in the same repeat.

    python benchmarks/training_speed.py [--methods per-hrl,robust-hrl,d3qn-ddpg,hids-drl]
        [--episodes 6] [--repeats 5] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import emit, reference_method, spread  # benchmarks run as scripts

from rampbench.config import EnvSettings
from rampbench.evaluation import make_env, run_episode
from rampbench.training import build_method

MAX_WARM_UP_EPISODES = 50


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


def learning_agent(method: str, scenario: str, seed: int):
    """(method, its environment) once the method updates (learning_starts 64)."""
    settings = EnvSettings(scenario=scenario)
    agent, info = build_method(method, settings, None, seed, {"learning_starts": 64})
    env = make_env(EnvSettings(**info["env"]), agent.action_mode)
    # fill until the method updates: a level may wait for more than learning_starts
    # (D3QN-DDPG's upper level for a batch of 5-decision segments, ~320 decisions)
    for warm in range(MAX_WARM_UP_EPISODES):
        stats: list[dict] = []
        run_episode(env, agent, seed + 999 + warm, deterministic=False, learn=True, stats=stats)
        if stats:
            return agent, env
    raise RuntimeError(f"{method} did not update in {MAX_WARM_UP_EPISODES} episodes")


def training(method: str, scenario: str, episodes: int, seed: int) -> tuple[float, float]:
    """Decisions/s of the training loop once learning is under way, and the updates per
    decision it made (the method's documented update-to-data ratio)."""
    agent, env = learning_agent(method, scenario, seed)
    n, updates, t0 = 0, 0, time.perf_counter()
    for ep in range(episodes):
        stats = []
        row, _ = run_episode(env, agent, seed + ep, deterministic=False, learn=True, stats=stats)
        n += int(row["decisions"])
        updates += len(stats)
    return n / (time.perf_counter() - t0), updates / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--methods", default="per-hrl,robust-hrl,d3qn-ddpg,hids-drl")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    methods = args.methods.split(",")
    reference = reference_method(methods)
    lines = [
        "## Training loop vs bare stepping (`benchmarks/training_speed.py`)",
        "",
        f"{args.episodes} episodes x {args.repeats} repeats per method, medium density,"
        " timed once every level learns (after warm-up episodes until the method's first"
        " update; learning_starts 64), at each method's documented update-to-data ratio;"
        " decisions/s, median (min-max); learning = what a decision of the training loop"
        " costs above bare stepping (acting, features, replay, updates). Each repeat"
        " measures every method and scenario once, in turn, so the machine's drift"
        f" reaches them alike; / {reference} = a method's learning cost over {reference}'s"
        " in the same repeat",
        "",
        "| method | scenario | bare stepping | training loop | ratio | learning ms / decision"
        f" | / {reference} | updates / decision |",
        "|---|---|---|---|---|---|---|---|",
    ]
    cells = [(m, sc) for m in methods for sc in ("cut-in", "cut-out")]
    bare_rates: dict = {c: [] for c in cells}
    training_rates: dict = {c: [] for c in cells}
    update_ratios: dict = {c: [] for c in cells}
    for rep in range(args.repeats):
        for scenario in ("cut-in", "cut-out"):
            for method in methods:
                cell = (method, scenario)
                bare_rates[cell].append(bare(scenario, args.episodes, 100 * rep))
                rate, per_decision = training(method, scenario, args.episodes, 100 * rep)
                training_rates[cell].append(rate)
                update_ratios[cell].append(per_decision)
        print(f"repeat {rep + 1} of {args.repeats} done", flush=True)

    def pairs(cell) -> list[tuple[float, float]]:
        return list(zip(training_rates[cell], bare_rates[cell], strict=True))

    def learning_ms(cell) -> list[float]:
        return [1e3 * (1.0 / train - 1.0 / bare) for train, bare in pairs(cell)]

    for method, scenario in cells:
        cell = (method, scenario)
        own, ref = learning_ms(cell), learning_ms((reference, scenario))
        relative = [a / r for a, r in zip(own, ref, strict=True)]
        speed_ratio = [train / bare for train, bare in pairs(cell)]
        lines.append(
            f"| {method} | {scenario} | {spread(bare_rates[cell])} "
            f"| {spread(training_rates[cell])} | {spread(speed_ratio, 2)} | {spread(own)} "
            f"| {spread(relative, 2)} | {spread(update_ratios[cell], 2)} |"
        )
    emit(lines, args.out)


if __name__ == "__main__":
    main()
