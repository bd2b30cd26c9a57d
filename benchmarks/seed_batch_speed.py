"""Seed batches against seeds alone, side by side: the CPU time per seed and decision of
the training loop, and of bare stepping (a random policy, the same episodes), for a
batch of S seeds trained together (``rampbench.seed_batch.train_seeds``) and for one
seed trained alone; the learning cost is their difference. Each repeat measures both,
in turn, so the machine's drift reaches them alike.

The runs learn from their 64th transition (``learning_starts`` 64), at the method's own
update-to-data ratio, with no validation; ``--episodes`` training episodes per seed are
timed, past each run's first.

    python benchmarks/seed_batch_speed.py [--methods per-hrl,robust-hrl,...] [--seeds 10]
        [--episodes 6] [--repeats 3] [--scenario cut-in] [--out results/bench.md]

The learning cost per seed and decision and the whole training loop's CPU time per seed
are both given alone and in the batch, with their ratios.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.config import EnvSettings
from rampbench.evaluation import make_env
from rampbench.seed_batch import train_seeds
from rampbench.training import train_seed


def trained(method: str, env: EnvSettings, seeds: list[int], episodes: int) -> tuple[float, int]:
    """(CPU seconds, decisions) of training ``seeds`` together."""
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"seed{s}" for s in seeds]
        t0 = time.process_time()
        errors = train_seeds(method, env, outs, seeds, episodes=episodes,
                             method_config={"learning_starts": 64})  # fmt: skip
        seconds = time.process_time() - t0
        if any(errors):
            raise RuntimeError(f"training stopped: {errors}")
        decisions = 0
        for out in outs:
            with open(out / "train_episodes.csv", newline="", encoding="utf-8") as fh:
                decisions += sum(int(r["decisions"]) for r in csv.DictReader(fh))
    return seconds, decisions


def trained_past_first(method: str, env: EnvSettings, seeds: list[int],
                       episodes: int) -> tuple[float, int]:  # fmt: skip
    """(CPU seconds, decisions) of training episodes 1 to ``episodes`` of ``seeds``
    together: a run of ``episodes`` + 1 minus a run of one episode, so that what every
    run pays once (its folder, environment, learner, the first episode before learning)
    cancels out, as it does over a paper-budget run."""
    t_long, n_long = trained(method, env, seeds, episodes + 1)
    t_short, n_short = trained(method, env, seeds, 1)
    return t_long - t_short, n_long - n_short


def bare(env: EnvSettings, seeds: list[int], episodes: int, first: int = 1) -> tuple[float, int]:
    """(CPU seconds, decisions) of a random policy on the same training episodes
    (``first`` to ``episodes``, as :func:`trained_past_first` times)."""
    sim = make_env(env, "hierarchical")
    rng = np.random.default_rng(0)
    decisions, t0 = 0, time.process_time()
    for seed in seeds:
        for episode in range(first, episodes + 1):
            _, info = sim.reset(seed=train_seed(seed, episode))
            done = False
            while not done:
                action = int(rng.choice(np.flatnonzero(info["action_mask"])))
                _, _, term, trunc, info = sim.step(action)
                decisions += 1
                done = term or trunc
    return time.process_time() - t0, decisions


def measure(method: str, env: EnvSettings, seeds: int, episodes: int, repeats: int) -> dict:
    """Per repeat: bare stepping, learning alone and in the batch (CPU ms per seed and
    decision), the whole loop's per-seed time alone and in the batch, and the ratios."""
    batch_seeds = list(range(seeds))
    rows: dict[str, list[float]] = {
        k: [] for k in ("bare", "alone", "batch", "ratio", "loop_alone", "loop_batch", "loop_ratio")
    }
    trained(method, env, batch_seeds[:2], 1)  # the process's first-call costs (imports,
    # compiled kernels from the cache, torch's first products), paid before any timing
    for _ in range(repeats):  # in turn, so that drift reaches both alike
        t_alone, n_alone = trained_past_first(method, env, [0], episodes)
        b_alone, nb_alone = bare(env, [0], episodes)
        t_batch, n_batch = trained_past_first(method, env, batch_seeds, episodes)
        b_batch, nb_batch = bare(env, batch_seeds, episodes)
        rows["bare"].append(1e3 * (b_alone + b_batch) / (nb_alone + nb_batch))
        loop_alone, loop_batch = 1e3 * t_alone / n_alone, 1e3 * t_batch / n_batch
        alone_ms = loop_alone - 1e3 * b_alone / nb_alone
        batch_ms = loop_batch - 1e3 * b_batch / nb_batch
        rows["alone"].append(alone_ms)
        rows["batch"].append(batch_ms)
        rows["ratio"].append(alone_ms / batch_ms)
        rows["loop_alone"].append(loop_alone)
        rows["loop_batch"].append(loop_batch)
        rows["loop_ratio"].append(loop_alone / loop_batch)
        print(method, {k: round(v[-1], 2) for k, v in rows.items()}, flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="per-hrl,robust-hrl,d3qn-ddpg,hids-drl")
    parser.add_argument("--seeds", type=int, default=10, help="seeds in the batch")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="cut-in")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    env = EnvSettings(scenario=args.scenario)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    lines = [
        f"## Seed batches: {args.seeds} seeds together vs one alone"
        " (`benchmarks/seed_batch_speed.py`)",
        "",
        f"{args.scenario}, the mixture; training episodes 1 to {args.episodes} of each seed"
        " (a run of one episode subtracted from a longer one: what a run pays once"
        " cancels), learning from the 64th transition at each method's own update-to-data ratio;"
        f" CPU ms per seed and decision, median (min-max) of {args.repeats} repeats, alone"
        " and batched measured in turn; learning = the training loop minus bare stepping"
        " (a random policy, the same episodes); the loop = the whole training loop per"
        " seed and decision",
        "",
        "| method | bare stepping | learning, alone | learning, batched | alone / batched |"
        " loop, alone | loop, batched | alone / batched |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method in methods:
        r = measure(method, env, args.seeds, args.episodes, args.repeats)
        lines.append(
            f"| {method} | {spread(r['bare'])} | {spread(r['alone'])} | {spread(r['batch'])} |"
            f" {spread(r['ratio'], 2)} | {spread(r['loop_alone'])} | {spread(r['loop_batch'])} |"
            f" {spread(r['loop_ratio'], 2)} |"
        )
    emit([*lines, ""], args.out)


if __name__ == "__main__":
    main()
