"""How fast each run learned, from its validation curve (``validation.csv``: greedy
success on the same held-out episodes every ``validate_every`` training episodes).

The paper credits prioritized replay with learning efficiency, which the final success
rate does not show; a run's curve does: the training episodes it took to first reach a
validation success threshold, and the area under its validation success curve (the mean
success over training, as a percentage). Validations that score 100 % are counted too:
where many do, the best-validation selection is choosing among ties.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from rampbench.report.folders import Run
from rampbench.report.statistics import label_order

THRESHOLD = 80.0  # validation success % a run must first reach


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


def learning_rows(runs: list[Run]) -> list[dict]:
    """Per scenario and configuration, over its finished, validated runs: how many, the
    median episodes to the threshold over those that reached it (and how many did),
    the validation AUC's mean, min and max, and the validations at 100 % (of all, and
    of the runs whose best, the selected one, was)."""
    groups: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for run in runs:
        if run.done and run.validation:
            groups[(run.scenario, run.label)].append(run)
    rows = []
    for (scenario, label), group in sorted(
        groups.items(), key=lambda kv: (kv[0][0], label_order(kv[0][1]))
    ):
        reached = [e for r in group if not math.isnan(e := episodes_to_threshold(r.validation))]
        aucs = [validation_auc(r.validation, int(r.config["episodes"])) for r in group]
        scores = [[float(v["success_rate"]) for v in r.validation] for r in group]
        rows.append({
            "scenario": scenario, "label": label, "runs": len(group),
            "episodes_to_threshold": float(np.median(reached)) if reached else math.nan,
            "reached": len(reached),
            "auc": float(np.mean(aucs)), "auc_min": min(aucs), "auc_max": max(aucs),
            "validations": sum(len(s) for s in scores),
            "validations_full": sum(x >= 100.0 for s in scores for x in s),
            "selected_full": sum(max(s) >= 100.0 for s in scores),
        })  # fmt: skip
    return rows
