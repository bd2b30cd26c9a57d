"""Does the compiled core change what happens? Trajectories and outcome rates against
stock highway-env objects.

1. Trajectories: whole episodes of a seeded random driver, every scenario and traffic
   condition (the drivers who may not yield, the situations and the obstacle
   included), on the compiled path and on the object path (``_common.PATHS``; with
   ``--against stock``, highway-env's own vehicle objects with the drivers' rule). Every vehicle's
   position is compared at every decision; reported: the largest deviation and, where it
   exceeds 1e-6 m, the first divergence (time, vehicle, its speed) — which, if the core
   is right, is float rounding amplified by a discrete or ill-conditioned step: a MOBIL
   threshold, a lane lookup, or highway-env's steering law at a standstill (it divides
   by max(|v|, 0.01) and takes the sign of v, so last-bit differences in a stopped
   vehicle's speed grow ×100 per step).
2. Outcomes: rule-based and random over ``--outcome-episodes`` held-out episodes (the
   evaluation protocol, seeds from 10000) on both paths, rates with 95 % Wilson
   intervals, whether each lies inside the other's, how many episodes end alike.

    python benchmarks/core_equivalence.py [--seeds 7] [--against objects|stock]
        [--outcome-episodes 200] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import PATHS, emit  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.agents import get_method
from rampbench.config import EnvSettings, EvalSettings
from rampbench.evaluation import evaluate, make_env
from rampbench.metrics import OUTCOMES, proportion_ci
from rampbench.scenarios import make
from rampbench.scenarios.conditions import CONDITIONS

TOLERANCE_M = 1e-6


def trajectory(scenario: str, condition: str, seed: int, path: str) -> tuple[list[dict], str]:
    """Per decision: vehicle id -> (position, speed), of one seeded random-driver episode."""
    env = make(scenario, {**PATHS[path], "condition": condition})
    _, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out, done = [], False
    while not done:
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        _, _, terminated, truncated, info = env.step(action)
        out.append({v.vid: (v.position.copy(), float(v.speed)) for v in env.road.vehicles})
        done = terminated or truncated
    return out, info["outcome"]


def compare(a: list[dict], b: list[dict], dt: float) -> tuple[float, tuple | None]:
    """(largest deviation [m], first divergence (t, what, its speed) or None)."""
    worst, first = 0.0, None
    for step, (sa, sb) in enumerate(zip(a, b, strict=False)):
        for vid in sa.keys() & sb.keys():
            d = float(np.abs(sa[vid][0] - sb[vid][0]).max())
            worst = max(worst, d)
            if d > TOLERANCE_M and first is None:
                first = ((step + 1) * dt, f"vehicle {vid}", sb[vid][1])
        if sa.keys() != sb.keys() and first is None:
            first = ((step + 1) * dt, "vehicle set", np.nan)
    if len(a) != len(b) and first is None:
        first = (min(len(a), len(b)) * dt, "episode length", np.nan)
    return worst, first


def trajectory_section(seeds: int, against: str) -> list[str]:
    conditions = [name for name, c in CONDITIONS.items() if c.weight > 0]
    lines = [
        f"## Compiled core vs the {against} path: trajectories (`benchmarks/core_equivalence.py`)",
        "",
        f"seeded random driver, {seeds} whole episodes per scenario and traffic condition"
        f" (seeds 0 .. {seeds - 1}; {2 * len(conditions) * seeds} episodes); every vehicle's"
        f" position at every decision, compiled vs {against}; divergence: a deviation above"
        f" {TOLERANCE_M:g} m",
        "",
        "| scenario | condition | episodes | decisions | same outcome | largest deviation m |"
        " episodes diverging | first divergences (seed: t s, what, its speed m/s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for scenario in ("cut-in", "cut-out"):
        for condition in conditions:
            worst, decisions, same, diverging = 0.0, 0, 0, []
            for seed in range(seeds):
                a, outcome_a = trajectory(scenario, condition, seed, "compiled")
                b, outcome_b = trajectory(scenario, condition, seed, against)
                w, first = compare(a, b, 0.5)
                worst = max(worst, w)
                decisions += len(b)
                same += outcome_a == outcome_b
                if first is not None:
                    diverging.append(f"{seed}: {first[0]:.1f}, {first[1]}, {first[2]:.2f}")
            lines.append(
                f"| {scenario} | {condition} | {seeds} | {decisions} | {same}/{seeds} |"
                f" {worst:.1e} | {len(diverging)} | {'; '.join(diverging) or '—'} |"
            )
            print(lines[-1], flush=True)
    return lines + [""]


def outcomes(method: str, scenario: str, path: str, episodes: int) -> tuple[list[dict], float]:
    settings = EvalSettings(
        method=method, env=EnvSettings(scenario=scenario), episodes=episodes, traces=0
    )
    cls = get_method(method)
    env = make_env(settings.env, cls.action_mode)
    t0 = time.perf_counter()
    rows, _ = evaluate(
        cls(env.observation_space, env.action_space), settings, env_extra=PATHS[path]
    )
    return rows, time.perf_counter() - t0


def outcome_section(n: int) -> list[str]:
    lines = [
        "## Compiled core vs stock highway-env: outcome rates (`benchmarks/core_equivalence.py`)",
        "",
        f"{n} evaluation episodes from seed 10000, medium density; rate % [95 % Wilson CI]",
        "",
        "| method | scenario | outcome | compiled | stock | each inside the other's CI |",
        "|---|---|---|---|---|---|",
    ]
    notes = []
    for method in ("rule-based", "random"):
        for scenario in ("cut-in", "cut-out"):
            fast_rows, fast_s = outcomes(method, scenario, "compiled", n)
            slow_rows, slow_s = outcomes(method, scenario, "stock", n)
            for outcome in OUTCOMES:
                k_fast = sum(r["outcome"] == outcome for r in fast_rows)
                k_slow = sum(r["outcome"] == outcome for r in slow_rows)
                ci_fast, ci_slow = proportion_ci(k_fast, n), proportion_ci(k_slow, n)
                r_fast, r_slow = 100 * k_fast / n, 100 * k_slow / n
                inside = ci_slow[0] <= r_fast <= ci_slow[1] and ci_fast[0] <= r_slow <= ci_fast[1]
                lines.append(
                    f"| {method} | {scenario} | {outcome} |"
                    f" {r_fast:.1f} [{ci_fast[0]:.1f}, {ci_fast[1]:.1f}] |"
                    f" {r_slow:.1f} [{ci_slow[0]:.1f}, {ci_slow[1]:.1f}] |"
                    f" {'yes' if inside else 'NO'} |"
                )
            same = sum(
                a["outcome"] == b["outcome"] for a, b in zip(fast_rows, slow_rows, strict=True)
            )
            notes.append(
                f"- {method}, {scenario}: {same}/{n} episodes end with the same outcome;"
                f" wall time {fast_s:.0f} s (compiled) vs {slow_s:.0f} s (stock)"
            )
            print("\n".join(lines[-4:]), flush=True)
    return lines + [""] + notes + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=7, help="episodes per scenario, condition")
    parser.add_argument("--against", choices=("objects", "stock"), default="objects")
    parser.add_argument("--outcome-episodes", type=int, default=200, help="0: skip")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    lines = trajectory_section(args.seeds, args.against)
    if args.outcome_episodes:
        lines += outcome_section(args.outcome_episodes)
    emit(lines, args.out)


if __name__ == "__main__":
    main()
