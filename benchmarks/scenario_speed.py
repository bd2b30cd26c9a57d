"""Scenario step rate: rampbench vs stock highway-env at the same vehicle count.

Stock reference: ``merge-generic-v0`` with the ego moved onto the ramp (as in
``highway-env-notes.md``), its Kinematics observation, DiscreteMetaAction, same
simulation / policy frequencies, ``vehicles_count`` set to rampbench's mean vehicle
count. rampbench is measured with its fast path on and off (the off path is stock
highway-env's lane lookup, neighbour search and collision loop on rampbench's road).
Random policies; each configuration runs ``--repeats`` times, interleaved, and the
median and spread (min-max) are reported, ratios computed within one run.

    python benchmarks/scenario_speed.py [--episodes 10] [--repeats 3] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from importlib.metadata import version
from itertools import repeat

import gymnasium as gym
import numpy as np
from _common import emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py
from highway_env.envs.merge_env import MergeGenericEnv

from rampbench.scenarios import make


class RampEgoMergeEnv(MergeGenericEnv):
    """Stock merge-generic road with the ego on the ramp instead of the main road."""

    def _make_vehicles(self) -> None:
        super()._make_vehicles()
        road = self.road
        ego = self.vehicle
        road.vehicles.remove(ego)
        lane = road.network.get_lane(("j", "k", 0))
        ego = self.action_type.vehicle_class(road, lane.position(30.0, 0.0), speed=20.0)
        road.vehicles.insert(0, ego)
        self.vehicle = ego


def run_stock(vehicles: int, episodes: int, seed: int, sim_hz: int, policy_hz: int):
    env = RampEgoMergeEnv(
        config={
            "vehicles_count": vehicles,
            "simulation_frequency": sim_hz,
            "policy_frequency": policy_hz,
            "neighbour_vehicles_connected_lanes": True,
        }
    )
    rng = np.random.default_rng(seed)
    decisions = 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        for _ in repeat(None, 60):  # 30 s at 2 Hz, as rampbench's time limit
            _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
            decisions += 1
            if term or trunc:
                break
    dt = time.perf_counter() - t0
    return decisions / dt, decisions * (sim_hz // policy_hz) / dt, len(env.road.vehicles)


def run_rampbench(scenario: str, fast: bool, episodes: int, seed: int, density: str, sensing: str):
    env = make(scenario, {"fast": fast, "density": density, "sensing": {"mode": sensing}})
    rng = np.random.default_rng(seed)
    decisions = 0
    counts = []
    frames = env.config["simulation_frequency"] // env.config["policy_frequency"]
    t0 = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
            decisions += 1
            counts.append(len(env.road.vehicles))
            done = term or trunc
    dt = time.perf_counter() - t0
    return decisions / dt, decisions * frames / dt, float(np.mean(counts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--densities", default="low,medium,high",
                        help="comma-separated density levels")  # fmt: skip
    parser.add_argument("--sensing", default="kalman")
    parser.add_argument("--out", default=None, help="append a Markdown section to this file")
    args = parser.parse_args()
    lines = [
        "## Scenario step rate (`benchmarks/scenario_speed.py`)",
        "",
        f"machine: {platform.machine()} ({os.cpu_count()} cores),"
        f" python {platform.python_version()}, highway-env {version('highway-env')},"
        f" gymnasium {gym.__version__}; sim 10 Hz / decisions 2 Hz; random policy;"
        f" {args.episodes} episodes x {args.repeats} repeats, median (min-max);"
        f" rampbench sensing {args.sensing}",
        "",
        "| scenario | density | vehicles | stock dec/s | rampbench fast dec/s |"
        " rampbench slow dec/s | fast/stock | fast/slow | fast sim steps/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    cases = [(s, d) for s in ("cut-in", "cut-out") for d in args.densities.split(",")]
    for scenario, density in cases:
        fast, slow, stock, ratio_stock, ratio_slow, steps = [], [], [], [], [], []
        vehicles = 0.0
        for r in range(args.repeats):
            f_dec, f_steps, vehicles = run_rampbench(
                scenario, True, args.episodes, 1000 * r, density, args.sensing
            )
            s_dec, _, _ = run_rampbench(
                scenario, False, args.episodes, 1000 * r, density, args.sensing
            )
            k_dec, _, _ = run_stock(round(vehicles), args.episodes, 1000 * r, 10, 2)
            fast.append(f_dec)
            slow.append(s_dec)
            stock.append(k_dec)
            steps.append(f_steps)
            ratio_stock.append(f_dec / k_dec)
            ratio_slow.append(f_dec / s_dec)
        lines.append(
            f"| {scenario} | {density} | {vehicles:.0f} | {spread(stock)} | {spread(fast)} |"
            f" {spread(slow)} | {spread(ratio_stock)} | {spread(ratio_slow)} |"
            f" {spread(steps)} |"
        )
        print(lines[-1], flush=True)
    emit(lines, args.out)


if __name__ == "__main__":
    main()
