"""How fast each run learned, from its validation curve (``validation.csv``: greedy
success on the same held-out episodes every ``validate_every`` training episodes).

The paper credits prioritized replay with learning efficiency, which the final success
rate does not show; a run's curve does: the training episodes it took to first reach a
validation success threshold, and the area under its validation success curve (the mean
success over training, as a percentage). Validations that score 100 % are counted too:
where many do, the best-validation selection is choosing among ties.

Two configurations' learning speeds are compared on their runs' AUCs with the training
seeds as the units (:func:`auc_comparison`): the difference of the means, a percentile
bootstrap interval with each side's seeds resampled, and Welch's t-test (``scipy.stats``).
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
from scipy import stats

from rampbench.report.folders import Run
from rampbench.report.statistics import label_order

THRESHOLD = 80.0  # validation success % a run must first reach
RESAMPLES = 2000


def episodes_to_threshold(validation: list[dict], threshold: float = THRESHOLD) -> float:
    """The training episode of the first validation at ``threshold`` % success or more
    (NaN: never reached)."""
    for row in validation:
        if float(row["success_rate"]) >= threshold:
            return float(row["episode"])
    return math.nan


def validation_auc(validation: list[dict], episodes: int) -> float:
    """The area under the validation success curve over the whole budget, divided by
    the budget: a run's mean validation success %. The curve starts at 0 % before any
    training (episode 0) and is linear between validations."""
    if not validation or episodes <= 0:
        return math.nan
    x = np.array([0.0] + [float(r["episode"]) for r in validation])
    y = np.array([0.0] + [float(r["success_rate"]) for r in validation])
    return float(np.trapezoid(y, x) / episodes)


def run_auc(run: Run) -> float:
    """One run's validation AUC over its configured budget."""
    return validation_auc(run.validation, int(run.config["episodes"]))


def auc_comparison(a: list[float], b: list[float], seed: int = 0) -> dict | None:
    """A − B in validation AUC points over training seeds (None below two seeds a side):
    the difference of the means, its 95 % percentile bootstrap interval (each side's seeds
    resampled on their own) and Welch's two-sided p, unadjusted."""
    if len(a) < 2 or len(b) < 2:
        return None
    x, y = np.asarray(a, float), np.asarray(b, float)
    interval = stats.bootstrap(
        (x, y), lambda u, v, axis=-1: u.mean(axis=axis) - v.mean(axis=axis),
        n_resamples=RESAMPLES, method="percentile", rng=np.random.default_rng(seed),
    ).confidence_interval  # fmt: skip
    return {"diff": float(x.mean() - y.mean()), "lo": float(interval.low),
            "hi": float(interval.high), "p": float(stats.ttest_ind(x, y, equal_var=False).pvalue),
            "seeds": f"{len(x)}/{len(y)}"}  # fmt: skip


def learning_rows(runs: list[Run]) -> list[dict]:
    """Per scenario and configuration, over its finished, validated runs: how many, the
    median episodes to the threshold over those that reached it (and how many did),
    the runs' validation AUCs with their mean, min and max, and the validations at
    100 % (of all, and of the runs whose best, the selected one, was)."""
    groups: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for run in runs:
        if run.done and run.validation:
            groups[(run.scenario, run.label)].append(run)
    rows = []
    for (scenario, label), group in sorted(
        groups.items(), key=lambda kv: (kv[0][0], label_order(kv[0][1]))
    ):
        reached = [e for r in group if not math.isnan(e := episodes_to_threshold(r.validation))]
        aucs = [run_auc(r) for r in group]
        scores = [[float(v["success_rate"]) for v in r.validation] for r in group]
        rows.append({
            "scenario": scenario, "label": label, "runs": len(group),
            "episodes_to_threshold": float(np.median(reached)) if reached else math.nan,
            "reached": len(reached),
            "aucs": aucs, "auc": float(np.mean(aucs)), "auc_min": min(aucs),
            "auc_max": max(aucs),
            "validations": sum(len(s) for s in scores),
            "validations_full": sum(x >= 100.0 for s in scores for x in s),
            "selected_full": sum(max(s) >= 100.0 for s in scores),
        })  # fmt: skip
    return rows
