"""Scenario step rate: rampbench vs stock highway-env at the same vehicle count.

Stock reference: ``merge-generic-v0`` with the ego moved onto the ramp (as in
``highway-env-notes.md``), its Kinematics observation, DiscreteMetaAction, same
simulation / policy frequencies, ``vehicles_count`` set to rampbench's mean vehicle
count. rampbench is measured on its three simulation paths (``_common.PATHS``): the
compiled traffic core (the default), the object fast path it replaced, and stock
highway-env objects on rampbench's road; sensing (V2V + Kalman) included in all.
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
from _common import PATHS, emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py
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


def run_rampbench(scenario: str, path: str, episodes: int, seed: int, density: str, sensing: str):
    config = {**PATHS[path], "density": density}
    config["sensing"] = {**config.get("sensing", {}), "mode": sensing}
    env = make(scenario, config)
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
        "| scenario | density | vehicles | highway-env dec/s | stock objects dec/s |"
        " object fast path dec/s | compiled dec/s | compiled / fast path |"
        " compiled / highway-env | compiled sim steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    run_rampbench("cut-in", "compiled", 1, 0, "medium", args.sensing)  # compile / load once
    cases = [(s, d) for s in ("cut-in", "cut-out") for d in args.densities.split(",")]
    for scenario, density in cases:
        rates: dict[str, list[float]] = {p: [] for p in (*PATHS, "highway-env")}
        vs_fast, vs_stock, steps = [], [], []
        vehicles = 0.0
        for r in range(args.repeats):  # interleaved, so drifts of the host hit all alike
            for path in PATHS:
                dec, sim, count = run_rampbench(
                    scenario, path, args.episodes, 1000 * r, density, args.sensing
                )
                rates[path].append(dec)
                if path == "compiled":
                    vehicles, sim_steps = count, sim
            stock_rate, _, _ = run_stock(round(vehicles), args.episodes, 1000 * r, 10, 2)
            rates["highway-env"].append(stock_rate)
            steps.append(sim_steps)
            vs_fast.append(rates["compiled"][-1] / rates["objects"][-1])
            vs_stock.append(rates["compiled"][-1] / rates["highway-env"][-1])
        lines.append(
            f"| {scenario} | {density} | {vehicles:.0f} | {spread(rates['highway-env'])} |"
            f" {spread(rates['stock'])} | {spread(rates['objects'])} |"
            f" {spread(rates['compiled'])} | {spread(vs_fast)} | {spread(vs_stock)} |"
            f" {spread(steps)} |"
        )
        print(lines[-1], flush=True)
    emit(lines, args.out)


if __name__ == "__main__":
    main()
