"""Reference policies on every traffic condition: success %, collision %, timeout %,
per scenario, on the same held-out episode seeds: the nine constant policies, random,
rule-based and the privileged driver with and without the hidden channel by default
(where decisions matter, and how much; the tables' reference rows come from ``make
reproduce``).

    python benchmarks/condition_floors.py --episodes 40 [--scenario cut-in]
        [--condition NAME ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys

from rampbench.agents import get_method
from rampbench.config import EnvSettings, EvalSettings
from rampbench.evaluation import evaluate, make_env
from rampbench.scenarios.conditions import condition_names
from rampbench.variants import CONSTANT_VARIANTS, method_overrides

REFERENCES = (
    *(("constant", variant) for variant in CONSTANT_VARIANTS),
    ("rule-based", ""), ("random", ""), ("privileged", ""),
    ("privileged", "no-hidden-channel"),
)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--scenario", action="append", choices=("cut-in", "cut-out"))
    parser.add_argument("--condition", action="append", choices=condition_names())
    parser.add_argument("--reference", action="append", help="method[+variant]")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rows = []
    for scenario in args.scenario or ("cut-in", "cut-out"):
        for condition in args.condition or condition_names():
            wanted = [tuple((r + "+").split("+")[:2]) for r in args.reference or []]
            for method, variant in wanted or REFERENCES:
                cls = get_method(method)
                env = EnvSettings(scenario=scenario, condition=condition)
                probe = make_env(env, cls.action_mode)
                config = method_overrides(variant, cls.default_config()) or None
                agent = cls(probe.observation_space, probe.action_space, config=config, seed=0)
                settings = EvalSettings(method=method, env=env, episodes=args.episodes, traces=0)
                # (no counterfactual copies: outcomes only, several times faster)
                _, summary = evaluate(
                    agent, settings, variant=variant, env_extra={"counterfactual_dv": False}
                )
                row = {"scenario": scenario, "condition": condition,
                       "reference": f"{method}+{variant}" if variant else method,
                       **{k: summary[k] for k in ("success_rate", "collision_rate",
                                                  "timeout_rate")}}  # fmt: skip
                rows.append(row)
                rates = "  ".join(
                    f"{k.removesuffix('_rate')} {row[k]:5.1f}"
                    for k in ("success_rate", "collision_rate", "timeout_rate")
                )
                print(f"{scenario:8} {condition:20} {row['reference']:36} {rates}", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    sys.exit(0)


if __name__ == "__main__":
    main()
