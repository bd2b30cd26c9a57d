"""The compiled core's speed against an earlier commit's, side by side in one run: ms
per decision (5 simulation steps and the sensing) of a seeded random driver at each
density, on a checkout of ``--baseline`` and on this one, interleaved repeat by repeat
so that the machine's load falls on both alike; reported with the mean vehicle count
(the ramps' lengths may differ between the two) and the cost per vehicle.

    python benchmarks/core_versions.py --baseline COMMIT [--densities 10,20,30,45]
        [--episodes 3] [--repeats 3] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import emit  # benchmarks run as scripts: python benchmarks/NAME.py

# runs inside each checkout: only the public API both versions share
PROBE = """
import json, sys, time
import numpy as np
from rampbench.scenarios import make

densities, episodes = json.loads(sys.argv[1]), int(sys.argv[2])
out = {}
for scenario in ("cut-in", "cut-out"):
    for density in densities:
        env = make(scenario, {"density": density})
        for warm in range(2):  # compile (or load) the kernels first
            _, info = env.reset(seed=900 + warm)
            done = False
            while not done:
                _, _, term, trunc, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
                done = term or trunc
        decisions, seconds, vehicles = 0, 0.0, 0
        for seed in range(episodes):
            _, info = env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            done = False
            while not done:
                action = int(rng.choice(np.flatnonzero(info["action_mask"])))
                t0 = time.perf_counter()
                _, _, term, trunc, info = env.step(action)
                seconds += time.perf_counter() - t0
                decisions += 1
                vehicles += len(env.road.vehicles)
                done = term or trunc
        out[f"{scenario} {density}"] = [decisions, seconds, vehicles / decisions]
print(json.dumps(out))
"""


def measure(root: Path, densities: list[float], episodes: int) -> dict[str, list[float]]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(densities), str(episodes)],
        cwd=root, env=env, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="the earlier commit")
    parser.add_argument("--densities", default="10,20,30,45")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    densities = [float(d) for d in args.densities.split(",")]
    here = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, check=True,
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old), args.baseline],
                       cwd=here, check=True)  # fmt: skip
        try:
            runs: dict[str, list[dict]] = {"baseline": [], "current": []}
            for _ in range(args.repeats):  # interleaved: the load falls on both alike
                runs["baseline"].append(measure(old, densities, args.episodes))
                runs["current"].append(measure(here, densities, args.episodes))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=here,
                           check=False)  # fmt: skip
    lines = [
        "## Compiled core against an earlier commit (`benchmarks/core_versions.py`)",
        "",
        f"baseline {args.baseline} vs current {head}; seeded random driver, {args.episodes}"
        f" episodes x {args.repeats} interleaved repeats per scenario and density; ms per"
        " decision (median over repeats, min-max), mean vehicles on the road, µs per"
        " vehicle and decision; current / baseline > 1 is slower",
        "",
        "| scenario | veh/km/lane | baseline vehicles | current vehicles | baseline ms |"
        " current ms | current / baseline ms | baseline µs/veh | current µs/veh |"
        " current / baseline per vehicle |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in runs["current"][0]:
        cells = {}
        for label, reps in runs.items():
            ms = np.array([1e3 * r[key][1] / r[key][0] for r in reps])
            vehicles = float(np.mean([r[key][2] for r in reps]))
            cells[label] = (ms, vehicles, np.median(ms) * 1e3 / vehicles)
        b, c = cells["baseline"], cells["current"]
        scenario, density = key.split()
        lines.append(
            f"| {scenario} | {float(density):g} | {b[1]:.0f} | {c[1]:.0f} |"
            f" {np.median(b[0]):.2f} ({b[0].min():.2f}-{b[0].max():.2f}) |"
            f" {np.median(c[0]):.2f} ({c[0].min():.2f}-{c[0].max():.2f}) |"
            f" {np.median(c[0]) / np.median(b[0]):.2f} | {b[2]:.0f} | {c[2]:.0f} |"
            f" {c[2] / b[2]:.2f} |"
        )
    emit(lines + [""], args.out)


if __name__ == "__main__":
    main()
