"""The paper's claims, each stated with what the paired comparisons show, in words.

Every finding is read off :func:`rampbench.report.paired.comparisons` (the difference
on common episodes, its two-level bootstrap interval, the seed-level Holm-adjusted p)
and, for prioritized replay's learning efficiency, off the validation curves (their
AUCs compared over training seeds, :func:`rampbench.report.learning.auc_comparison`);
the V2V claim is about safety too, so its collision rates are compared the same way.
A comparison the grid cannot resolve is a finding too: "not detectable at this power",
with the difference a comparison of 10 seeds a side would detect given the variance
seen. The paper's gaps were measured on its condition (medium density), so each claim
is also read there, with the paper's gap placed against that interval: the mixture's
harder traffic is ours, and a gap there says nothing of the paper's magnitude.
"""

from __future__ import annotations

import math

from rampbench.report.learning import THRESHOLD, auc_comparison, learning_rows
from rampbench.report.paired import (
    Z_POWER,
    at_condition,
    compare,
    holm_adjust,
    outcome_table,
    p_value_text,
)
from rampbench.report.statistics import paper_values

ALPHA = 0.05
PAPER_CONDITION = "medium"
# the paper's tables per scenario: its comparison table, then its ablation table
PAPER_TABLES = {"cut-in": ("I", "III"), "cut-out": ("II", "IV")}

# (claim, A, B): the paper's claims as comparisons of PER-HRL with a baseline or variant
CLAIMS: tuple[tuple[str, str, str], ...] = (
    ("PER-HRL succeeds more often than Robust-HRL", "per-hrl", "robust-hrl"),
    ("PER-HRL succeeds more often than D3QN-DDPG", "per-hrl", "d3qn-ddpg"),
    ("PER-HRL succeeds more often than HIDS-DRL", "per-hrl", "hids-drl"),
    ("the graph attention adds 0.7–1.6 points", "per-hrl", "per-hrl+no-gat"),
    ("the safety field adds 0.7–1.6 points", "per-hrl", "per-hrl+no-safety-field"),
    ("the LSTM adds 0.7–1.6 points", "per-hrl", "per-hrl+no-lstm"),
    ("V2V improves decisions and reduces collisions", "per-hrl", "per-hrl+no-v2v"),
    ("Kalman filtering of V2V helps (ours)", "per-hrl", "per-hrl+no-kalman"),
    (
        "prioritized replay improves learning efficiency (and final success)",
        "per-hrl",
        "per-hrl+no-per",
    ),
)
# the paper credits V2V with fewer collisions as well as better decisions
COLLISION_CLAIMS = {("per-hrl", "per-hrl+no-v2v")}
# and prioritized replay with learning efficiency, which the validation curves show
EFFICIENCY_CLAIMS = {("per-hrl", "per-hrl+no-per")}


def verdict(row: dict) -> str:
    """What one comparison says, in words: higher, lower, or not resolved (and why)."""
    diff, lo, hi, p = row["diff"], row["lo"], row["hi"], row.get("p_holm", math.nan)
    interval = f"{diff:+.1f} points [{lo:+.1f}, {hi:+.1f}]"
    p_text = f"p {p_value_text(p)}"
    sign = "higher" if diff > 0 else "lower"
    if (lo > 0 or hi < 0) and not math.isnan(p) and p < ALPHA:
        return f"{sign}: {interval}, {p_text} (Holm)"
    if lo > 0 or hi < 0:
        return (f"{sign} on these episodes, {interval}, but not across seeds ({p_text}, "
                "Holm): not established")  # fmt: skip
    if not math.isnan(p) and p < ALPHA:  # the seeds agree, the common episodes do not
        return (f"{sign} across seeds ({p_text}, Holm), but the interval reaches zero, "
                f"{interval}: not established")  # fmt: skip
    mdd = row.get("mdd10", math.nan)
    detect = "" if math.isnan(mdd) else f"; 10 seeds a side would detect {mdd:.1f}"
    return f"not detectable at this power: {interval}, {p_text} (Holm){detect}"


def precision(row: dict) -> str:
    """The interval's half-width and the seed spread behind it: what 10 seeds a side
    would leave of it from the seeds alone (the common episodes add their own part)."""
    half = (row["hi"] - row["lo"]) / 2
    spreads = [s for s in (row.get("sd_a", math.nan), row.get("sd_b", math.nan))
               if not math.isnan(s)]  # fmt: skip
    text = f"half-width {half:.1f} at {row['seeds']} seeds"
    if not spreads:
        return text
    at_10 = row["mdd10"] * 1.96 / Z_POWER  # the detectable difference's spread, at 95 %
    sds = " / ".join(f"{s:.1f}" for s in spreads)
    return f"{text} (per-seed SD {sds} points; 10 seeds a side: ±{at_10:.1f} from the seeds alone)"


def findings_markdown(table_rows: dict[tuple[str, str], list[dict]], runs: list) -> list[str]:
    """The findings section. ``table_rows``: (scenario, condition) -> that table's
    comparisons (:func:`rampbench.report.paired.comparisons`); ``runs``: the run
    folders, for the validation curves."""
    scenarios = sorted({s for s, _ in table_rows})
    if not scenarios:
        return []
    out = [
        "## Findings: the paper's claims against the grid",
        "",
        "Each claim as a paired comparison on the mixture (its common episodes, as in "
        "`Paired comparisons` above): the difference in success points with its 95 % "
        "interval and the seed-level p, Holm-adjusted within its table. A claim holds "
        "here when the interval excludes zero and the adjusted p is below 0.05; per "
        "condition, how many of the named conditions show each direction by the same "
        "rule. The paper's gaps are on its condition (medium density): each claim is "
        "read there too, with the paper's gap against that interval. Half-width: of the "
        "mixture's interval, with the spread of each side's per-seed success rates that "
        "sets most of it. For V2V, whose claim is also one of safety, the collision "
        "rates are compared the same way on the mixture and at medium density (their two "
        "p-values Holm-adjusted together). For prioritized replay, credited with "
        "learning efficiency, the runs' validation AUCs are compared with the training "
        "seeds as the units (difference of the means, a bootstrap interval over each "
        "side's seeds, Welch's p, Holm over the scenarios).",
        "",
    ]
    paper = paper_values()
    learning = {(r["scenario"], r["label"]): r for r in learning_rows(runs)}
    speed = _auc_reads(learning, scenarios)
    for claim, a, b in CLAIMS:
        lines = []
        for scenario in scenarios:
            mixture = _find(table_rows.get((scenario, "mixture"), []), a, b)
            if mixture is None:
                continue
            per_condition = [
                r for (s, c), rows in table_rows.items()
                if s == scenario and c != "mixture" and (r := _find(rows, a, b)) is not None
            ]  # fmt: skip
            up = sum(_holds(r, +1) for r in per_condition)
            down = sum(_holds(r, -1) for r in per_condition)
            lines.append(
                f"  - {scenario}, mixture: {verdict(mixture)}; {precision(mixture)}; per "
                f"condition: higher in {up}, lower in {down}, unresolved in "
                f"{len(per_condition) - up - down} of {len(per_condition)}."
            )
            medium = _find(table_rows.get((scenario, PAPER_CONDITION), []), a, b)
            if medium is not None:
                against = _against_paper(medium, paper_gap(paper, scenario, a, b))
                lines.append(f"  - {scenario}, the paper's condition ({PAPER_CONDITION}): "
                             f"{verdict(medium)}{against}.")  # fmt: skip
            if (a, b) in COLLISION_CLAIMS:
                lines += _collisions(runs, scenario, a, b)
            if (a, b) in EFFICIENCY_CLAIMS:
                lines += _efficiency(learning.get((scenario, a)), learning.get((scenario, b)),
                                     speed.get((scenario, a, b)), scenario)  # fmt: skip
        out.append(f"- **{claim}** ({a} − {b}):")
        out += lines or ["  - not in this grid (no runs of both)."]
    out.append("")
    return out


def _find(rows: list[dict], a: str, b: str) -> dict | None:
    return next((r for r in rows if r["a"] == a and r["b"] == b), None)


def paper_gap(paper: dict, scenario: str, a: str, b: str) -> float:
    """The paper's success difference a − b on ``scenario``, from the one of its tables
    that prints both (NaN when none does, as for the variants it has no row of)."""
    for table in PAPER_TABLES.get(scenario, ()):
        if (table, a) in paper and (table, b) in paper:
            return round(paper[(table, a)][0] - paper[(table, b)][0], 1)
    return math.nan


def _against_paper(row: dict, gap: float) -> str:
    """Where the paper's gap falls against this comparison's interval."""
    if math.isnan(gap):
        return ""
    where = ("below the interval" if gap < row["lo"] else "above the interval"
             if gap > row["hi"] else "within the interval")  # fmt: skip
    return f"; the paper's gap {gap:+.1f}, {where}"


def _holds(row: dict, direction: int) -> bool:
    p = row.get("p_holm", math.nan)
    excludes = row["lo"] > 0 if direction > 0 else row["hi"] < 0
    return excludes and not math.isnan(p) and p < ALPHA


def _efficiency(
    full: dict | None, uniform: dict | None, compared: dict | None, scenario: str
) -> list[str]:
    """Prioritized replay on learning speed: the validation curves' AUC and episodes to
    the threshold, PER-HRL against uniform replay, and the AUCs compared over seeds."""
    if full is None or uniform is None:
        return []
    t = f"{THRESHOLD:g} %"
    test = "" if compared is None else f"; AUC, A − B over seeds: {verdict(compared)}"
    return [
        f"  - {scenario}, learning speed: validation AUC {full['auc']:.1f} % "
        f"({full['auc_min']:.1f}–{full['auc_max']:.1f}) with prioritized replay, "
        f"{uniform['auc']:.1f} % ({uniform['auc_min']:.1f}–{uniform['auc_max']:.1f}) "
        f"uniform; episodes to {t} (median): {_episodes(full)} against {_episodes(uniform)}"
        f"{test}."
    ]


def _auc_reads(learning: dict[tuple[str, str], dict],
               scenarios: list[str]) -> dict[tuple[str, str, str], dict]:  # fmt: skip
    """(scenario, A, B) -> A − B in validation AUC over the runs' seeds for each
    efficiency claim, with Holm over these reads (one per scenario and claim)."""
    reads = {
        (s, a, b): row
        for s in scenarios
        for a, b in sorted(EFFICIENCY_CLAIMS)
        if (s, a) in learning and (s, b) in learning
        and (row := auc_comparison(learning[(s, a)]["aucs"], learning[(s, b)]["aucs"]))
        is not None
    }  # fmt: skip
    holm_adjust(list(reads.values()))
    return reads


def _collisions(runs: list, scenario: str, a: str, b: str) -> list[str]:
    """A − B in collision points on the mixture and the paper's condition, paired on
    common episodes as the success comparisons are; Holm over these two reads."""
    table = outcome_table([r for r in runs if r.scenario == scenario and r.label in (a, b)],
                          [], "collision")  # fmt: skip
    reads = []
    for condition in ("mixture", PAPER_CONDITION):
        here = at_condition(table, scenario, condition)
        if a in here and b in here and (row := compare(here, a, b)) is not None:
            reads.append((condition, row))
    holm_adjust([row for _, row in reads])
    return [f"  - {scenario}, collisions, {condition}: {verdict(row)}." for condition, row in reads]


def _episodes(row: dict) -> str:
    e = row["episodes_to_threshold"]
    reached = f"{row['reached']} of {row['runs']} runs"
    return f"never ({reached})" if math.isnan(e) else f"{e:.0f} ({reached})"
