"""Variants (which method each applies to) and the same-budget learning-rate sweep:
variants that scale every method's rates, the choice rule, and ``rampbench tune``."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from rampbench.agents import available_methods
from rampbench.config import EnvSettings
from rampbench.report.folders import Run
from rampbench.report.tuning import (
    adopted_in_defaults,
    choose,
    criterion,
    criterion_episodes,
    current_learning_rates,
    tuning_markdown,
)
from rampbench.training import build_method
from rampbench.tuning import LR_SCALES, tuning_grid
from rampbench.variants import CONSTANT_VARIANTS, VARIANTS, learning_rate_keys, method_overrides

LEARNERS = [m for m, cls in available_methods().items() if cls.trainable]


def unpadded(markdown: str) -> str:
    """A Markdown table without the padding that aligns its columns (pandas' writer pads
    each cell to its column's width)."""
    return re.sub(r" +\|", " |", markdown)


def optimizer_rates(agent) -> list[float]:
    return sorted(
        g["lr"]
        for v in vars(agent).values() if isinstance(v, torch.optim.Optimizer)
        for g in v.param_groups
    )  # fmt: skip


@pytest.mark.parametrize("method", LEARNERS)
def test_lr_variants_scale_every_learning_rate_and_nothing_else(method):
    default, _ = build_method(method, EnvSettings(scenario="cut-in"), None, 0)
    doubled, _ = build_method(method, EnvSettings(scenario="cut-in"), "lr-x2", 0)
    keys = learning_rate_keys(default.config)
    assert keys, f"{method} has no learning rate the sweep could scale"
    for k, v in default.config.items():
        assert doubled.config[k] == (2 * v if k in keys else v), k
    # the optimizers really run at the scaled rates, every one of them
    assert optimizer_rates(doubled) == pytest.approx([2 * r for r in optimizer_rates(default)])
    assert optimizer_rates(default)  # the check above compares something
    assert method_overrides("lr-x0.5", default.config) == {k: default.config[k] / 2 for k in keys}


def test_lr_variant_refuses_a_method_without_learning_rates():
    with pytest.raises(KeyError, match="no learning rate"):
        method_overrides("lr-x2", {"gamma": 0.99})


def test_the_grid_holds_every_method_scale_and_scenario():
    jobs = tuning_grid(LEARNERS, ["cut-in", "cut-out"])
    assert len(jobs) == len(LEARNERS) * len(LR_SCALES) * 2
    assert {j.variant for j in jobs} == {"", "lr-x0.5", "lr-x2"}
    assert {j.profile for j in jobs} == {"tune"} and {j.episodes for j in jobs} == {300}
    per_method = len(LR_SCALES) * 2
    assert [j.method for j in jobs[::per_method]] == LEARNERS  # method by method


def fake_run(
    method: str, variant: str, scenario: str, late: list[float], early=100.0, rates=None
) -> Run:
    """A finished run of 300 episodes whose validations are ``early`` in the first half
    and ``late`` after; ``rates``: its learning rates at x1 (default lr 1e-3)."""
    validation = [
        {"episode": 50.0, "success_rate": early},
        {"episode": 150.0, "success_rate": early},
    ]
    validation += [{"episode": 200.0 + 50 * i, "success_rate": v} for i, v in enumerate(late)]
    config = {"method": method, "variant": variant, "scenario": scenario, "seed": 0,
              "episodes": 300, "profile": "tune", "validation": {"every": 50, "episodes": 20},
              "method_config": {"lr": 1e-3, "gamma": 0.99}}  # fmt: skip
    scale = {"lr-x0.5": 0.5, "lr-x2": 2.0}.get(variant, 1.0)
    if rates is not None:
        config["method_config"] = {"gamma": 0.99, **{k: v * scale for k, v in rates.items()}}
    return Run(path=Path("x"), config=config, train=[], eval=[], validation=validation, done=True)


def test_criterion_reads_the_second_half_of_validation_only():
    assert criterion(fake_run("m", "", "cut-in", [20.0, 40.0], early=100.0)) == 30.0
    assert math.isnan(criterion(fake_run("m", "", "cut-in", [])))


def test_criterion_counts_its_late_validation_episodes():
    assert criterion_episodes(fake_run("m", "", "cut-in", [20.0, 40.0, 60.0])) == 60


def both(
    method: str, variant: str, cut_in: list[float], cut_out: list[float], rates=None
) -> list[Run]:
    return [
        fake_run(method, variant, "cut-in", cut_in, rates=rates),
        fake_run(method, variant, "cut-out", cut_out, rates=rates),
    ]


def test_a_scale_replaces_the_default_only_when_clearly_better():
    runs = [
        # a: x0.5 far better than the default (80 points on 60 episodes a scenario)
        *both("a", "lr-x0.5", [100.0] * 3, [100.0] * 3), *both("a", "", [20.0] * 3, [20.0] * 3),
        *both("a", "lr-x2", [60.0] * 3, [60.0] * 3),
        # b: x2 five points better: within the noise, the default stays
        *both("b", "lr-x0.5", [50.0] * 3, [50.0] * 3), *both("b", "", [55.0] * 3, [55.0] * 3),
        *both("b", "lr-x2", [60.0] * 3, [60.0] * 3),
        # c: a scenario missing -> undecided
        *both("c", "lr-x0.5", [50.0] * 3, [50.0] * 3), *both("c", "", [50.0] * 3, [50.0] * 3),
        fake_run("c", "lr-x2", "cut-in", [50.0] * 3),
    ]  # fmt: skip
    choice = choose(runs, ["cut-in", "cut-out"])
    assert choice["a"]["chosen"] == 0.5 and choice["a"]["scores"][1.0] == 20.0
    assert choice["b"]["chosen"] == 1.0 and choice["b"]["scores"][2.0] > choice["b"]["scores"][1.0]
    assert choice["c"]["chosen"] is None
    # the standard error of a 55 % score over 2 x 60 episodes: about 4.5 points
    assert 4.0 < choice["b"]["standard_errors"][1.0] < 5.0
    runs.append(fake_run("c", "lr-x2", "cut-out", [50.0] * 3))
    assert choose(runs, ["cut-in", "cut-out"])["c"]["chosen"] == 1.0  # a three-way tie
    text = tuning_markdown(runs, ["cut-in", "cut-out"], Path("results/tune/runs"))
    assert "| a | lr 0.001 | x0.5 | 100.0 | 100.0 | 100.0 ± 1.1 | **yes** |" in unpadded(text)
    assert "differs from the swept default for: a (x0.5)" in text and "b (x" not in text


def sweep_of(method: str, rates: dict, winner: str) -> list[Run]:
    """A decided sweep of ``method`` swept from ``rates`` at x1, won clearly by ``winner``."""
    return [run for variant in ("lr-x0.5", "", "lr-x2")
            for run in both(method, variant, [100.0 if variant == winner else 10.0] * 3,
                            [100.0 if variant == winner else 10.0] * 3, rates=rates)]  # fmt: skip


def test_the_table_says_whether_this_codes_defaults_are_the_chosen_rates():
    current = current_learning_rates("hids-drl")
    assert current and all(v > 0 for v in current.values())
    # swept from twice today's rates and won by x0.5: today's defaults are the choice
    halved = choose(sweep_of("hids-drl", {k: 2 * v for k, v in current.items()}, "lr-x0.5"),
                    ["cut-in", "cut-out"])["hids-drl"]  # fmt: skip
    assert halved["chosen"] == 0.5 and adopted_in_defaults("hids-drl", halved) is True
    # swept from today's rates and won by x2: not adopted
    runs = sweep_of("hids-drl", current, "lr-x2")
    doubled = choose(runs, ["cut-in", "cut-out"])["hids-drl"]
    assert doubled["chosen"] == 2.0 and adopted_in_defaults("hids-drl", doubled) is False
    text = tuning_markdown(runs, ["cut-in", "cut-out"], Path("results/tune/runs"))
    assert "- hids-drl: " in text and "**not** the chosen rates" in text
    assert adopted_in_defaults("not-a-method", doubled) is None


def test_tune_command_trains_each_scale_and_writes_the_sweep_table(tmp_path):
    root = tmp_path / "tune"
    r = subprocess.run(
        [sys.executable, "-m", "rampbench.cli", "tune", "--methods", "d3qn-ddpg",
         "--scenario", "cut-in", "--profile", "smoke", "--workers", "1", "--out", str(root)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    rates = {}
    for name in ("d3qn-ddpg", "d3qn-ddpg+lr-x0.5", "d3qn-ddpg+lr-x2"):
        folder = root / "runs" / "cut-in" / name / "seed0"
        assert (folder / "DONE").exists() and (folder / "eval_summary.json").exists()
        rates[name] = json.loads((folder / "config.json").read_text())["method_config"]["upper_lr"]
    assert rates["d3qn-ddpg+lr-x0.5"] * 4 == pytest.approx(rates["d3qn-ddpg+lr-x2"])
    table = (root / "tuning.md").read_text()
    assert "| d3qn-ddpg |" in unpadded(table) and "x0.5" in table and "Not decided yet" in table
    data = json.loads((root / "tuning.json").read_text())
    assert data["d3qn-ddpg"]["chosen_scale"] is None  # smoke runs have no validation
    bad = subprocess.run([sys.executable, "-m", "rampbench.cli", "tune", "--methods", "random"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "unknown learning method" in bad.stderr


# which variant applies to which method: the paper's ablations and the history padding
# to the methods that have the switch; the rest to every learner
APPLIES = {"no-gat": ["per-hrl"], "no-safety-field": ["per-hrl"], "no-lstm": ["per-hrl"],
           "no-per": ["per-hrl"], "pad-first": ["per-hrl", "robust-hrl"]}  # fmt: skip


APPLIES.update({name: ["constant"] for name in CONSTANT_VARIANTS})
APPLIES["no-hidden-channel"] = ["privileged"]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_variant_builds_for_the_methods_it_names_and_changes_something(variant):
    spec = VARIANTS[variant]
    if variant in CONSTANT_VARIANTS:  # the constant policies: one of them is the default
        agent, _ = build_method("constant", EnvSettings(scenario="cut-in"), variant, 0)
        assert agent.config == spec["method"]
    for method in APPLIES.get(variant, LEARNERS) if variant not in CONSTANT_VARIANTS else ():
        agent, info = build_method(method, EnvSettings(scenario="cut-in"), variant, 0)
        default, default_info = build_method(method, EnvSettings(scenario="cut-in"), None, 0)
        assert agent.config != default.config or info != default_info, (variant, method)
    for method in set(LEARNERS) - set(APPLIES.get(variant, LEARNERS)):
        with pytest.raises(ValueError, match="unknown config keys"):
            build_method(method, EnvSettings(scenario="cut-in"), variant, 0)
    assert spec["description"]
