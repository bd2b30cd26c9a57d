"""Does the fast path change what happens? Rule-based outcome rates, fast path on and off.

Same seeds, same driver; stock highway-env's lane lookup, neighbour search and
collision loop (``fast=False``) against rampbench's (``fast=True``). Reports outcome
rates with 95 % Wilson intervals, whether each pair of rates lies inside the other's
interval, and how many episodes ended identically.

    python benchmarks/fast_path_equivalence.py [--episodes 200] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import time

from _common import emit  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.agents import get_method
from rampbench.config import EnvSettings, EvalSettings
from rampbench.evaluation import evaluate, make_env
from rampbench.metrics import OUTCOMES, proportion_ci


def run(scenario: str, fast: bool, episodes: int) -> tuple[list[dict], float]:
    settings = EvalSettings(
        method="rule-based", env=EnvSettings(scenario=scenario), episodes=episodes, traces=0
    )
    cls = get_method("rule-based")
    env = make_env(settings.env, cls.action_mode)
    t0 = time.perf_counter()
    rows, _ = evaluate(
        cls(env.observation_space, env.action_space), settings, env_extra={"fast": fast}
    )
    return rows, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--out", default=None)
    parser.add_argument("--scenario", action="append", choices=["cut-in", "cut-out"],
                        help="only these scenarios (default: both)")  # fmt: skip
    args = parser.parse_args()
    n = args.episodes
    lines = [
        "## Fast path on vs off (`benchmarks/fast_path_equivalence.py`)",
        "",
        f"rule-based, {n} episodes from seed 10000, medium density; rate % [95 % Wilson CI]",
        "",
        "| scenario | outcome | fast on | fast off | each inside the other's CI |",
        "|---|---|---|---|---|",
    ]
    notes = []
    for scenario in args.scenario or ("cut-in", "cut-out"):
        fast_rows, fast_s = run(scenario, True, n)
        slow_rows, slow_s = run(scenario, False, n)
        for outcome in OUTCOMES:
            k_fast = sum(r["outcome"] == outcome for r in fast_rows)
            k_slow = sum(r["outcome"] == outcome for r in slow_rows)
            ci_fast, ci_slow = proportion_ci(k_fast, n), proportion_ci(k_slow, n)
            r_fast, r_slow = 100 * k_fast / n, 100 * k_slow / n
            inside = ci_slow[0] <= r_fast <= ci_slow[1] and ci_fast[0] <= r_slow <= ci_fast[1]
            lines.append(
                f"| {scenario} | {outcome} | {r_fast:.1f} [{ci_fast[0]:.1f}, {ci_fast[1]:.1f}] |"
                f" {r_slow:.1f} [{ci_slow[0]:.1f}, {ci_slow[1]:.1f}] |"
                f" {'yes' if inside else 'NO'} |"
            )
        same = sum(a["outcome"] == b["outcome"] for a, b in zip(fast_rows, slow_rows, strict=True))
        notes.append(
            f"- {scenario}: {same}/{n} episodes end with the same outcome;"
            f" wall time {fast_s:.0f} s (fast) vs {slow_s:.0f} s (off)"
        )
        print("\n".join(lines[-4:]), flush=True)
    emit(lines + [""] + notes, args.out)


if __name__ == "__main__":
    main()
