"""How the cost grows: per-decision time vs number of vehicles, replay time vs size.

Vehicles: rampbench's cut-in and cut-out with the traffic density raised from 5 to 60
vehicles per km per lane (mean vehicle count reported), random policy, the compiled core
against the object fast path (``_common.PATHS``); ms per decision, Kalman sensing
included, and the compiled path's cost per vehicle. Replay: sample + combined-TD priority
update of a batch of 64 in a prioritized buffer of 10 k ... 1 M transitions.

    python benchmarks/scaling.py [--episodes 4] [--repeats 3] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import PATHS, emit, spread, time_it  # benchmarks run as scripts

from rampbench.agents.replay import ReplayBuffer
from rampbench.scenarios import make

DENSITIES = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0)  # veh/km/lane
REPLAY_SIZES = (10_000, 100_000, 1_000_000)


def ms_per_decision(scenario: str, density: float, path: str, episodes: int, seed: int):
    env = make(scenario, {**PATHS[path], "density": density})
    rng = np.random.default_rng(seed)
    n, counts, t0 = 0, [], time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(int(rng.integers(6)))
            counts.append(len(env.road.vehicles))
            n += 1
            done = term or trunc
    return 1e3 * (time.perf_counter() - t0) / n, float(np.mean(counts))


def replay_us(size: int, repeats: int, inner: int = 200) -> list[float]:
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(size, {"x": ((4,), "float32")}, prioritized=True, seed=0)
    buf.data["x"][:] = 0.0
    buf.size, buf.pos = size, 0  # filled: priorities set below, contents irrelevant
    buf.update_priorities(np.arange(size), rng.random(size))

    def step() -> None:
        index, _, _ = buf.sample(64, 0.4)
        buf.update_td(index, rng.random(64), rng.random(64))

    return time_it(step, repeats, inner)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    parser.add_argument("--parts", default="vehicles,replay", help="comma-separated")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    lines: list[str] = []
    if "vehicles" in parts:
        lines += vehicle_section(args.episodes, args.repeats)
    if "replay" in parts:
        lines += replay_section(args.repeats)
    emit(lines, args.out)


def vehicle_section(episodes: int, repeats: int) -> list[str]:
    lines = [
        "## Cost vs number of vehicles (`benchmarks/scaling.py`)",
        "",
        f"random policy, {episodes} episodes x {repeats} repeats; ms per decision"
        " (5 simulation steps + sensing), median (min-max)",
        "",
        "| scenario | density veh/km/lane | mean vehicles | compiled ms/decision |"
        " object fast path ms/decision | fast path / compiled | compiled µs per vehicle |",
        "|---|---|---|---|---|---|---|",
    ]
    ms_per_decision("cut-in", 20.0, "compiled", 1, 0)  # compile / load once
    for scenario in ("cut-in", "cut-out"):
        for density in DENSITIES:
            fast, slow, ratio, count = [], [], [], 0.0
            for r in range(repeats):
                f, count = ms_per_decision(scenario, density, "compiled", episodes, 100 * r)
                s, _ = ms_per_decision(scenario, density, "objects", episodes, 100 * r)
                fast.append(f)
                slow.append(s)
                ratio.append(s / f)
            per_vehicle = [1e3 * f / count for f in fast]
            lines.append(
                f"| {scenario} | {density:.0f} | {count:.0f} | {spread(fast)} | {spread(slow)} |"
                f" {spread(ratio)} | {spread(per_vehicle, 0)} |"
            )
            print(lines[-1], flush=True)
    return lines + [""]


def replay_section(repeats: int) -> list[str]:
    lines = [
        "## Replay cost vs size (`benchmarks/scaling.py`)",
        "",
        f"sample + combined-TD update, batch 64; µs per call, median (min-max) of"
        f" {repeats} repeats",
        "",
        "| transitions | µs per sample+update |",
        "|---|---|",
    ]
    for size in REPLAY_SIZES:
        lines.append(f"| {size} | {spread(replay_us(size, repeats), 0)} |")
        print(lines[-1], flush=True)
    return lines


if __name__ == "__main__":
    main()
