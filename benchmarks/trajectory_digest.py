"""A digest of what the simulation produces, to show that a change keeps every bit.

Plays seeded random-driver episodes on the compiled path (both scenarios, every named
condition, counterfactual ΔV on, as the evaluation runs them) and hashes, per episode,
every observation, reward, the terminal info and the trace's tables (ego, others,
counterfactual). A change meant to leave results alone
— a faster kernel, less Python on the hot path, code moved — must print the same
digests before and after: run this in a worktree of the base commit and in the working
copy, and compare.

    python benchmarks/trajectory_digest.py [--seeds 4] [--path compiled]
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np
from _common import PATHS  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.scenarios import make
from rampbench.scenarios.conditions import condition_names

# every named condition the grid evaluates: the densities, the obstacle, the mixture, the
# critical situations, highway-env's own driver
CONDITIONS = tuple({"condition": name} for name in condition_names())


def _feed(h, value) -> None:
    """Hash a nested observation / info value by its bytes (dict keys sorted)."""
    if isinstance(value, dict):
        for key in sorted(value):
            h.update(str(key).encode())
            _feed(h, value[key])
    elif isinstance(value, (list, tuple)):
        for item in value:
            _feed(h, item)
    elif isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    else:
        h.update(repr(value).encode())


def episode_digest(scenario: str, condition: dict, seed: int, path: str) -> str:
    """sha256 (16 hex digits) of one seeded random-driver episode."""
    env = make(scenario, {**PATHS[path], **condition, "counterfactual_dv": True})
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    _feed(h, obs)
    done = False
    while not done:
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        obs, reward, terminated, truncated, info = env.step(action)
        _feed(h, (obs, float(reward), bool(terminated), bool(truncated)))
        done = terminated or truncated
    _feed(h, info)
    trace = env.trace
    if trace is not None:
        _feed(h, (trace.ego(), trace.others(), trace.counterfactual() or {}))
    env.close()
    return h.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--path", default="compiled", choices=sorted(PATHS))
    args = parser.parse_args()
    total = hashlib.sha256()
    for scenario in ("cut-in", "cut-out"):
        for condition in CONDITIONS:
            digests = [episode_digest(scenario, condition, s, args.path) for s in range(args.seeds)]
            total.update(" ".join(digests).encode())
            name = ",".join(f"{k}={v}" for k, v in condition.items())
            print(f"{scenario:8s} {name:30s} {' '.join(digests)}", flush=True)
    print(f"total {total.hexdigest()[:16]}")


if __name__ == "__main__":
    main()
