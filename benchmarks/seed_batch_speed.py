"""Seed batches against seeds alone, side by side: the CPU time per seed and decision of
the training loop, and of bare stepping (a random policy, the same episodes), for a
batch of S seeds trained together (``rampbench.seed_batch.train_seeds``) and for one
seed trained alone; the learning cost is their difference. Each repeat measures both,
in turn, so the machine's drift reaches them alike.

The runs learn from their 64th transition (``learning_starts`` 64), at the method's own
update-to-data ratio, with no validation; ``--episodes`` training episodes per seed.

    python benchmarks/seed_batch_speed.py [--method per-hrl] [--seeds 10] [--episodes 6]
        [--repeats 3] [--scenario cut-in] [--out results/bench.md]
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


def bare(env: EnvSettings, seeds: list[int], episodes: int) -> tuple[float, int]:
    """(CPU seconds, decisions) of a random policy on the same training episodes."""
    sim = make_env(env, "hierarchical")
    rng = np.random.default_rng(0)
    decisions, t0 = 0, time.process_time()
    for seed in seeds:
        for episode in range(episodes):
            _, info = sim.reset(seed=train_seed(seed, episode))
            done = False
            while not done:
                action = int(rng.choice(np.flatnonzero(info["action_mask"])))
                _, _, term, trunc, info = sim.step(action)
                decisions += 1
                done = term or trunc
    return time.process_time() - t0, decisions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="per-hrl")
    parser.add_argument("--seeds", type=int, default=10, help="seeds in the batch")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="cut-in")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    env = EnvSettings(scenario=args.scenario)
    batch_seeds = list(range(args.seeds))
    rows: dict[str, list[float]] = {k: [] for k in ("bare", "alone", "batch", "ratio")}
    for _ in range(args.repeats):  # in turn, so that drift reaches both alike
        t_alone, n_alone = trained(args.method, env, [0], args.episodes)
        b_alone, nb_alone = bare(env, [0], args.episodes)
        t_batch, n_batch = trained(args.method, env, batch_seeds, args.episodes)
        b_batch, nb_batch = bare(env, batch_seeds, args.episodes)
        bare_ms = 1e3 * (b_alone + b_batch) / (nb_alone + nb_batch)
        alone_ms = 1e3 * t_alone / n_alone - 1e3 * b_alone / nb_alone
        batch_ms = 1e3 * t_batch / n_batch - 1e3 * b_batch / nb_batch
        rows["bare"].append(bare_ms)
        rows["alone"].append(alone_ms)
        rows["batch"].append(batch_ms)
        rows["ratio"].append(alone_ms / batch_ms)
        print({k: round(v[-1], 2) for k, v in rows.items()}, flush=True)
    emit([
        f"## Seed batches: {args.method}, {args.seeds} seeds together vs one alone"
        " (`benchmarks/seed_batch_speed.py`)",
        "",
        f"{args.scenario}, the mixture; {args.episodes} training episodes per seed,"
        f" learning from the 64th transition; CPU ms per seed and decision, median"
        f" (min-max) of {args.repeats} repeats, the two measured in turn; learning = the"
        " training loop minus bare stepping (a random policy, the same episodes)",
        "",
        "| bare stepping | learning, alone | learning, in the batch | alone / batch |",
        "|---|---|---|---|",
        f"| {spread(rows['bare'])} | {spread(rows['alone'])} | {spread(rows['batch'])} |"
        f" {spread(rows['ratio'])} |",
        "",
    ], args.out)  # fmt: skip


if __name__ == "__main__":
    main()
