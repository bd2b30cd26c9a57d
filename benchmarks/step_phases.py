"""Where a decision's time goes: the compiled path's bare stepping split by phase.

Each phase of ``RampEnv.step`` (and, indented, the parts inside one) is timed with
``perf_counter_ns`` around the call, which costs far less than a profiler's per-call
hook, so the shares are those of an unprofiled run to within a few per cent. Random
policy, medium density by default; the phases per simulation step run five times per
decision.

    python benchmarks/step_phases.py [--episodes 6] [--density medium] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Callable

import numpy as np
from _common import emit  # benchmarks run as scripts: python benchmarks/NAME.py

import rampbench.scenarios.ramp_env as ramp_env
from rampbench.scenarios import make

# (label, owner, attribute, nested): owner "env" is the environment, "module" ramp_env's
# namespace, otherwise an attribute of the environment rebuilt at every reset
PHASES = (
    ("command (planner, target-lane speed)", "env", "_command", False),
    ("car following (sensed view + rules)", "env", "_follow", False),
    ("sensed view (also inside command)", "env", "_sensed_view", True),
    ("road act (traffic kernels + ego controllers)", "road", "act", False),
    ("road step (kinematics, collisions, write-back)", "road", "step", False),
    ("lane-change tracking", "env", "_track_lane_change", False),
    ("sensing and trace", "env", "_sense_and_record", False),
    ("truth frame", "module", "truth_frame", True),
    ("V2V + Kalman", "sensor", "sense", True),
    ("trace rows", "trace", "record", True),
    ("outcome check", "module", "check_outcome", False),
    ("traffic upkeep (spawn / remove)", "traffic", "maintain", False),
    ("observation", "env", "_observe", False),
    ("reward, ΔV, info", "env", "_reward", False),
    ("reward, ΔV, info", "env", "_speed_impact", False),
    ("reward, ΔV, info", "env", "_info", False),
)


def _timed(fn: Callable, label: str, spent: Counter) -> Callable:
    """``fn`` adding its time to ``spent[label]`` while ``spent["on"]`` (inside a step)."""

    def wrapper(*args, **kwargs):
        if not spent["on"]:
            return fn(*args, **kwargs)
        t = time.perf_counter_ns()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[label] += time.perf_counter_ns() - t

    return wrapper


def measure(scenario: str, density: str, episodes: int, seed: int = 0):
    """(ms per decision, {label: ms per decision}, decisions) of random episodes."""
    env = make(scenario, {"density": density})
    spent: Counter = Counter()
    originals = {name: getattr(ramp_env, name) for _, owner, name, _ in PHASES if owner == "module"}
    for label, owner, name, _ in PHASES:
        if owner == "env":
            setattr(env, name, _timed(getattr(env, name), label, spent))
        elif owner == "module":
            setattr(ramp_env, name, _timed(originals[name], label, spent))
    rng = np.random.default_rng(seed)
    decisions, total = 0, 0
    try:
        env.reset(seed=seed)
        env.step(0)  # kernels compiled or loaded before the clock runs
        for ep in range(episodes):
            env.reset(seed=seed + 1 + ep)
            for label, owner, name, _ in PHASES:  # the objects a reset rebuilt
                target = getattr(env, owner, None) if owner not in ("env", "module") else None
                if target is not None:
                    setattr(target, name, _timed(getattr(target, name), label, spent))
            done = False
            while not done:
                action = int(rng.integers(env.action_space.n))
                spent["on"] = 1  # a reset's own calls are not a decision's
                t0 = time.perf_counter_ns()
                _, _, term, trunc, _ = env.step(action)
                total += time.perf_counter_ns() - t0
                spent["on"] = 0
                decisions += 1
                done = term or trunc
    finally:
        for name, fn in originals.items():
            setattr(ramp_env, name, fn)
    del spent["on"]
    per = {label: ns / decisions / 1e6 for label, ns in spent.items()}
    return total / decisions / 1e6, per, decisions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--density", default="medium")
    parser.add_argument("--out", default=None, help="append a Markdown section to this file")
    args = parser.parse_args()
    results = {sc: measure(sc, args.density, args.episodes) for sc in ("cut-in", "cut-out")}
    lines = [
        "## Where a decision's time goes (`benchmarks/step_phases.py`)",
        "",
        f"compiled path, bare stepping, random policy, {args.density} density,"
        f" {args.episodes} episodes per scenario; ms per decision (share of the step);"
        " indented rows are parts of the row above them",
        "",
        "| phase | " + " | ".join(results) + " |",
        "|---|" + "---|" * len(results),
    ]
    labels = list(dict.fromkeys(label for label, *_ in PHASES))
    nested = {label for label, _, _, inner in PHASES if inner}
    for label in labels:
        cells = []
        for total, per, _ in results.values():
            ms = per.get(label, 0.0)
            cells.append(f"{ms:.2f} ({100 * ms / total:.0f} %)")
        name = f"&nbsp;&nbsp;↳ {label}" if label in nested else label
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    top = [label for label in labels if label not in nested]
    rest = [
        f"{total - sum(per.get(label, 0.0) for label in top):.2f}"
        for total, per, _ in results.values()
    ]
    lines.append("| other (the step's own bookkeeping) | " + " | ".join(rest) + " |")
    lines.append(
        "| **whole step** | "
        + " | ".join(f"**{total:.2f}** ({n} decisions)" for total, _, n in results.values())
        + " |"
    )
    emit(lines, args.out)


if __name__ == "__main__":
    main()
