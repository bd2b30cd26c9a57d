"""The numbers behind the tables: per (table, method, scenario) rows recomputed from the
episode rows with :mod:`rampbench.metrics`, beside the paper's values.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from rampbench import metrics
from rampbench.report.folders import CONDITION_ORDER, METHOD_ORDER, Evaluation, Run

# -- Tables I-IV and the extended tables ------------------------------------------------
PAPER_TABLES = Path(__file__).resolve().parent.parent / "data" / "paper_tables.csv"


COMPARISON = ("robust-hrl", "d3qn-ddpg", "hids-drl", "per-hrl")


ABLATION = ("per-hrl+no-gat", "per-hrl+no-safety-field", "per-hrl+no-lstm", "per-hrl")


TABLES = {
    "I": ("cut-in", "comparison", COMPARISON),
    "II": ("cut-out", "comparison", COMPARISON),
    "III": ("cut-in", "ablation", ABLATION),
    "IV": ("cut-out", "ablation", ABLATION),
}


REFERENCE_ROWS = ("rule-based", "random")


FULL_METHOD = "per-hrl"


# per-seed aggregate keys of metrics.summarize, as the tables name them
STATS = {
    "success": "success_rate", "collision": "collision_rate", "timeout": "timeout_rate",
    "off_road": "off_road_rate", "dv": "speed_impact_kmh", "mean_speed": "mean_speed_kmh",
    "lane_changes": "lane_changes_per_episode", "time_to_goal": "time_to_goal_s",
    "min_ttc": "min_ttc_s", "max_jerk": "max_abs_jerk",
    "dv_observed": "speed_impact_observed_kmh", "dv_lane": "speed_impact_lane_kmh",
    "merge_deficit": "merge_speed_deficit_kmh",
    "dv_episodes": "episodes_with_dv",
    "unsafe_changes": "unsafe_start_pct", "unsafe_episodes": "unsafe_episode_pct",
    "start_gap": "min_start_gap_m", "actor_low": "actor_min", "actor_high": "actor_max",
}  # fmt: skip


def pinned_seeds(row: dict) -> list[int]:
    """The seeds of a trained row whose actor sat at one bound for their whole
    evaluation (:func:`rampbench.metrics.actor_pinned`)."""
    if row["kind"] != "trained":
        return []
    ranges = zip(row["seeds"], row["actor_low"], row["actor_high"], strict=True)
    return [seed for seed, low, high in ranges if metrics.actor_pinned(low, high)]


def label_order(label: str) -> tuple:
    """per-hrl, its variants, the baselines, then the references."""
    if label == FULL_METHOD:
        return (0, label)
    if label.startswith(FULL_METHOD + "+"):
        return (1, label)
    if label in REFERENCE_ROWS:
        return (3, REFERENCE_ROWS.index(label))
    return (2, label)


def paper_values() -> dict[tuple[str, str], tuple[float, float]]:
    """(table, our method label) -> (success %, ΔV km/h) as the paper prints them."""
    out = {}
    with open(PAPER_TABLES, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            label = r["method"].replace("per-hrl-", "per-hrl+")
            out[(r["table"], label)] = (float(r["success_rate_pct"]), float(r["speed_impact_kmh"]))
    return out


def reference_rows(evaluations: list[Evaluation]) -> list[dict]:
    """One aggregated row per evaluation, in a fixed order."""
    out = []
    for ev in evaluations:
        agg = ev.summary
        n = int(agg["episodes"])
        lo, hi = metrics.proportion_ci(agg["success_rate"] * n / 100.0, n)
        out.append(
            {
                "scenario": ev.settings["scenario"],
                "condition": ev.condition,
                "method": ev.settings["method"],
                "sensing": ev.settings.get("sensing", "kalman"),
                "episodes": n,
                "success_pct": agg["success_rate"],
                "success_ci95_lo": lo,
                "success_ci95_hi": hi,
                "collision_pct": agg["collision_rate"],
                "timeout_pct": agg["timeout_rate"],
                "off_road_pct": agg["off_road_rate"],
                "speed_impact_kmh": agg["speed_impact_kmh"],
                "episodes_with_dv": int(agg["episodes_with_dv"]),
                "mean_speed_kmh": agg["mean_speed_kmh"],
                "lane_changes_per_episode": agg["lane_changes_per_episode"],
                "time_to_goal_s": agg["time_to_goal_s"],
                "min_ttc_s": agg["min_ttc_s"],
                "max_abs_jerk": agg["max_abs_jerk"],
            }
        )
    out.sort(
        key=lambda r: (
            r["scenario"],
            CONDITION_ORDER.get(r["condition"], 5),
            METHOD_ORDER.get(r["method"], 1),
            r["method"],
            r["sensing"],
        )
    )
    return out


def method_rows(runs: list[Run], references: list[Evaluation]) -> dict[tuple[str, str], dict]:
    """(scenario, method label) -> its statistics at medium density: one value per seed
    for trained methods, the one evaluation of a reference, and the pooled episode
    successes (for the probability of improvement)."""
    return {(r["scenario"], r["method"]): r for r in condition_rows(runs, references)
            if r["condition"] == "medium"}  # fmt: skip


def tables_rows(runs: list[Run], references: list[Evaluation]) -> list[dict]:
    """One row per (table, method) of Tables I-IV: ours beside the paper's values;
    ablation tables also list our extra variants when they were run."""
    stats = method_rows(runs, references)
    paper = paper_values()
    rows = []
    for table, (scenario, kind, labels) in TABLES.items():
        extra = sorted(
            (lab for (sc, lab) in stats if sc == scenario and lab.startswith(FULL_METHOD + "+")
             and lab not in labels),
            key=label_order,
        ) if kind == "ablation" else []  # fmt: skip
        for label in (*labels[:-1], *extra, labels[-1], *REFERENCE_ROWS):
            p = paper.get((table, label), (math.nan, math.nan))
            empty = {"kind": "missing", "seeds": [], "episodes": 0, "pooled": [],
                     **{k: [] for k in STATS}}  # fmt: skip
            rows.append({"table": table, "scenario": scenario, "method": label,
                         **stats.get((scenario, label), empty),
                         "paper_success": p[0], "paper_dv": p[1]})  # fmt: skip
    return rows


def extended_rows(runs: list[Run], references: list[Evaluation]) -> list[dict]:
    """Every method and variant per scenario with all metrics, the IQM of success over
    seeds and the probability that PER-HRL beats it."""
    stats = method_rows(runs, references)
    rows = []
    for (scenario, label), st in sorted(
        stats.items(), key=lambda kv: (kv[0][0], label_order(kv[0][1]))
    ):
        full = stats.get((scenario, FULL_METHOD))
        poi = (
            metrics.probability_of_improvement(full["pooled"], st["pooled"])
            if full is not None and label != FULL_METHOD
            else math.nan
        )
        rows.append({"scenario": scenario, "method": label, **st,
                     "iqm_success": metrics.iqm(st["success"]) if st["kind"] == "trained"
                     else math.nan, "p_full_better": poi})  # fmt: skip
    return rows


def condition_rows(runs: list[Run], references: list[Evaluation]) -> list[dict]:
    """(scenario, condition, method) rows: trained runs per seed (their own evaluation,
    under the condition they trained on, and their ``conditions/`` evaluations),
    references as evaluated."""
    out: dict[tuple[str, str, str], dict] = {}
    for r in sorted(runs, key=lambda r: r.seed):
        for (condition, rows), agg in zip(r.evaluated, r.summaries, strict=True):
            if not rows:
                continue
            row = out.setdefault(
                (r.scenario, condition, r.label),
                {"kind": "trained", "seeds": [], "episodes": 0, "pooled": [],
                 **{k: [] for k in STATS}},
            )  # fmt: skip
            row["seeds"].append(r.seed)
            row["episodes"] += len(rows)
            row["pooled"] += [float(x["outcome"] == "success") for x in rows]
            for k, key in STATS.items():
                row[k].append(agg.get(key, math.nan))
    for ev in references:
        if ev.settings.get("sensing", "kalman") != "kalman":
            continue
        agg = ev.summary
        variant = ev.settings.get("variant") or ""
        name = f"{ev.settings['method']}+{variant}" if variant else ev.settings["method"]
        out[(ev.settings["scenario"], ev.condition, name)] = {
            "kind": "reference", "seeds": [], "episodes": len(ev.rows),
            "pooled": [float(x["outcome"] == "success") for x in ev.rows],
            **{k: [agg.get(key, math.nan)] for k, key in STATS.items()},
        }  # fmt: skip
    return [{"scenario": k[0], "condition": k[1], "method": k[2], **v} for k, v in out.items()]


def interval(row: dict, key: str) -> tuple[float, float, float]:
    """(mean, lo, hi) of a statistic: trained, the mean over seeds with its 95 % bootstrap
    CI over seeds (two seeds or more); a reference, its value, with the Wilson interval
    for the success rate. NaN where there is no value or no interval."""
    vals = [v for v in row[key] if not math.isnan(v)]
    if not vals:
        return math.nan, math.nan, math.nan
    mean = float(np.mean(vals))
    if row["kind"] == "reference" and key == "success":
        return (mean, *metrics.proportion_ci(mean * row["episodes"] / 100.0, row["episodes"]))
    if row["kind"] == "trained" and len(vals) > 1:
        return (mean, *metrics.bootstrap_ci(vals))
    return mean, math.nan, math.nan


def best_constant(rows: list[dict]) -> dict | None:
    """Of ``rows`` (one scenario and condition), the constant policy with the highest
    mean success: the floor that never looks at traffic (None: none evaluated)."""
    constants = [r for r in rows if r["method"].startswith("constant+")]
    return max(constants, key=lambda r: interval(r, "success")[0], default=None)
