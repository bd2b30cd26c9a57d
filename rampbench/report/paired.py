"""Paired comparisons on common episodes: every trained row against the best constant
policy and the privileged driver of its condition, the full method against each of its
variants, and PER-HRL against each baseline, on the episode seeds both were evaluated
on.

A comparison of A with B reads each one's success (1 or 0) per training seed and common
episode; its difference is the mean over the episodes of A's seed-mean minus B's. Its
95 % interval is a two-level percentile bootstrap: the training seeds of each trained
side resampled (each side its own), and the common episodes resampled once for both,
so the episode-to-episode variation that both sides share cancels, and the seed
variation stays. The detectable difference at n seeds is what a two-sided test at 5 %
finds with 80 % power when each side's per-seed success rates vary as they do here:
2.8 · sqrt(s_A² / n + s_B² / n) (a reference has no seeds: s = 0); it sizes the seed
count a comparison needs.

Its p-value takes the training seeds as the units (the seed-to-seed variation is what
decides whether a method is better, not the episode count): on the common episodes,
Welch's t-test of A's per-seed success rates against B's when both are trained, and a
one-sample t-test of A's per-seed rates against the reference's rate when B is one
(``scipy.stats``). The p-values of one table (a scenario and condition) are adjusted by
Holm's step-down method (``statsmodels``), which holds the family-wise error at 5 %.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from rampbench.report import frames
from rampbench.report.folders import Evaluation, Run
from rampbench.scenarios.conditions import condition_names

RESAMPLES = 2000
Z_POWER = 1.96 + 0.84  # two-sided 5 %, 80 % power


Outcomes = dict[int, dict[int, float]]  # training seed (-1: a reference) -> episode seed -> 0/1


def outcome_table(runs: list[Run], references: list[Evaluation],
                  outcome: str = "success") -> dict[tuple, Outcomes]:  # fmt: skip
    """(scenario, condition, method) -> whether each episode ended in ``outcome``
    (success, or collision for the claims about safety), per training seed and episode
    seed."""
    out: dict[tuple, Outcomes] = {}
    for r in runs:
        for condition, rows in r.evaluated:
            if rows and (ended := _indicators(rows, outcome)):
                seeds = out.setdefault((r.scenario, condition, r.label), {})
                seeds[r.seed] = ended
    for ev in references:
        if ev.settings.get("sensing", "kalman") != "kalman":
            continue
        variant = ev.settings.get("variant") or ""
        name = f"{ev.settings['method']}+{variant}" if variant else ev.settings["method"]
        if ended := _indicators(ev.rows, outcome):
            out[(ev.settings["scenario"], ev.condition, name)] = {-1: ended}
    return out


def _indicators(rows: list[dict], outcome: str) -> dict[int, float]:
    """Episode seed -> 1 if it ended in ``outcome``; rows that do not name their seed
    (older files) cannot be paired and are left out."""
    return {
        int(x["seed"]): float(x["outcome"] == outcome)
        for x in rows
        if x.get("seed") not in (None, "")
    }


def paired_difference(a: np.ndarray, b: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """(difference, lo, hi) in points of success of A (seeds × episodes) over B, on the
    same episodes (columns), with the two-level bootstrap's 95 % interval."""
    rng = np.random.default_rng(seed)
    diff = 100.0 * float(a.mean() - b.mean())
    # each draw picks n_e episodes, then len(a) seeds of A and len(b) of B (a side with
    # one row picks none): one call with each pick's bound gives that same stream
    n_e = a.shape[1]
    sides = [n for n in (len(a), len(b)) if n > 1]
    bounds = np.concatenate([np.full(n, n) for n in (n_e, *sides)])
    picks = rng.integers(0, np.tile(bounds, RESAMPLES)).reshape(RESAMPLES, len(bounds))
    episodes, *rows = np.split(picks, np.cumsum([n_e, *sides])[:-1], axis=1)
    rows_a = rows.pop(0) if len(a) > 1 else np.zeros((RESAMPLES, 1), int)
    rows_b = rows.pop(0) if len(b) > 1 else np.zeros((RESAMPLES, 1), int)
    draws = _resampled_means(a, rows_a, episodes) - _resampled_means(b, rows_b, episodes)
    lo, hi = np.percentile(100.0 * draws, [2.5, 97.5])
    return diff, float(lo), float(hi)


def _resampled_means(x: np.ndarray, rows: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """Per draw k, ``x[rows[k]][:, episodes[k]].mean()`` from how often each seed and
    episode is drawn: x holds successes (0 or 1), so the sums are whole numbers, exact
    in floating point, and each mean is the very float the indexed matrix gives."""
    seed_counts = _counts(rows, x.shape[0])
    episode_counts = _counts(episodes, x.shape[1])
    sums = ((seed_counts @ x) * episode_counts).sum(axis=1)
    return sums / (rows.shape[1] * episodes.shape[1])


def _counts(draws: np.ndarray, n: int) -> np.ndarray:
    """draws (draws × picks of 0..n-1) -> draws × n: how often each index is picked."""
    offsets = n * np.arange(len(draws))[:, None]
    return np.bincount((draws + offsets).ravel(), minlength=n * len(draws)).reshape(-1, n)


def detectable_difference(a: np.ndarray, b: np.ndarray, n: int) -> float:
    """The smallest difference (points) a comparison at ``n`` seeds a side detects (5 %,
    80 % power), from the per-seed success rates' spread here; NaN where no trained
    side has two seeds."""
    spreads = [seed_spread(x) for x in (a, b)]
    if all(math.isnan(s) for s in spreads):
        return math.nan
    return Z_POWER * math.sqrt(sum(s * s for s in spreads if not math.isnan(s)) / n)


def seed_spread(x: np.ndarray) -> float:
    """The standard deviation (points) of one side's per-seed success rates on the common
    episodes; NaN for a reference or a single seed."""
    return 100.0 * float(np.std(x.mean(axis=1), ddof=1)) if len(x) > 1 else math.nan


def seed_test(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p-value of A − B (seeds × common episodes each) with the training seeds
    as units; NaN where it is undefined (no side with two seeds, or no spread)."""
    rate_a, rate_b = a.mean(axis=1), b.mean(axis=1)
    if np.ptp(rate_a) == 0 and np.ptp(rate_b) == 0:  # one seed a side, or all alike
        return math.nan  # a t statistic has no variance to divide by
    # a side without spread (a reference, or seeds that agree): Welch's test reduces
    # exactly to the other side's one-sample test against its value
    if np.ptp(rate_b) == 0:
        p = stats.ttest_1samp(rate_a, rate_b[0]).pvalue
    elif np.ptp(rate_a) == 0:
        p = stats.ttest_1samp(rate_b, rate_a[0]).pvalue
    else:
        p = stats.ttest_ind(rate_a, rate_b, equal_var=False).pvalue
    return float(p)


def holm_adjust(rows: list[dict]) -> list[dict]:
    """Sets each row's ``p_holm``: its ``p`` adjusted over the rows as one family."""
    for row, q in zip(rows, holm([float(row["p"]) for row in rows]), strict=True):
        row["p_holm"] = q
    return rows


def holm(p_values: list[float]) -> list[float]:
    """Holm-adjusted p-values (``statsmodels``); NaN stays NaN and is not counted."""
    from statsmodels.stats.multitest import multipletests

    known = [k for k, p in enumerate(p_values) if not math.isnan(p)]
    out = [math.nan] * len(p_values)
    if known:
        adjusted = multipletests([p_values[k] for k in known], method="holm")[1]
        for k, q in zip(known, adjusted, strict=True):
            out[k] = float(q)
    return out


def _matrix(outcomes: Outcomes, episodes: list[int]) -> np.ndarray:
    return np.array([[by_episode[e] for e in episodes] for _, by_episode in
                     sorted(outcomes.items())])  # fmt: skip


def comparisons(table: dict[tuple, Outcomes], scenario: str, condition: str) -> list[dict]:
    """The condition's comparisons: each trained row against the best constant policy
    and the privileged driver, and each full method against its variants."""
    here = at_condition(table, scenario, condition)
    trained = sorted(m for m, o in here.items() if -1 not in o)
    constants = [m for m in here if m.startswith("constant+")]
    pairs: list[tuple[str, str]] = []
    if constants:
        best = max(constants, key=lambda m: np.mean(list(here[m][-1].values())))
        pairs += [(m, best) for m in trained]
    if "privileged" in here:
        pairs += [(m, "privileged") for m in trained]
    pairs += [(full, m) for m in trained if "+" in m
              for full in [m.split("+")[0]] if full in here]  # fmt: skip
    if "per-hrl" in here:  # the method against each baseline
        pairs += [("per-hrl", m) for m in trained if m != "per-hrl" and "+" not in m]
    return holm_adjust([row for a, b in pairs if (row := compare(here, a, b)) is not None])


def at_condition(table: dict[tuple, Outcomes], scenario: str, condition: str
                 ) -> dict[str, Outcomes]:  # fmt: skip
    """Each method's outcomes under one scenario and condition."""
    return {m: o for (s, c, m), o in table.items() if s == scenario and c == condition}


def compare(here: dict[str, Outcomes], a: str, b: str) -> dict | None:
    """A − B on the episodes both were evaluated on (None: none in common): the
    difference in points with its interval, the seed-level p (unadjusted), and the
    detectable differences and seed spreads behind them."""
    common = sorted(set.intersection(*(set(x) for x in (*here[a].values(), *here[b].values()))))
    if not common:
        return None
    ma, mb = _matrix(here[a], common), _matrix(here[b], common)
    diff, lo, hi = paired_difference(ma, mb)
    seeds = "/".join("ref" if -1 in here[m] else str(len(here[m])) for m in (a, b))
    return {"a": a, "b": b, "seeds": seeds, "episodes": len(common),
            "diff": diff, "lo": lo, "hi": hi, "p": seed_test(ma, mb),
            "mdd3": detectable_difference(ma, mb, 3),
            "mdd10": detectable_difference(ma, mb, 10),
            "sd_a": seed_spread(ma), "sd_b": seed_spread(mb)}  # fmt: skip


def paired_tables(runs: list[Run], references: list[Evaluation]) -> dict[tuple, list[dict]]:
    """(scenario, condition) -> its comparisons, for every named condition with a
    trained row, in the report's order."""
    table = outcome_table(runs, references)
    order = {name: k for k, name in enumerate(condition_names())}
    keys = sorted({(s, c) for (s, c, m), o in table.items() if -1 not in o and c in order},
                  key=lambda k: (k[0], order[k[1]]))  # fmt: skip
    return {key: rows for key in keys if (rows := comparisons(table, *key))}


def paired_markdown(tables: dict[tuple, list[dict]]) -> list[str]:
    """The section: per scenario and condition with a trained row, its comparisons
    (:func:`paired_tables`)."""
    if not tables:
        return []
    out = [
        "## Paired comparisons on common episodes",
        "",
        "A − B: the mean over the episode seeds both were evaluated on of A's success "
        "(mean over its training seeds) minus B's, in points, with a 95 % two-level "
        "bootstrap interval (training seeds of each trained side, and the common episodes "
        "for both, resampled; 2 000 draws). B is the condition's best constant policy, the "
        "privileged driver, or a variant of the full method. Detectable: the smallest "
        "difference a comparison with 3 / 10 seeds a side finds (two-sided 5 %, 80 % "
        "power) when the per-seed success rates vary as much as they do here. p: "
        "two-sided, the training seeds as units (Welch's t-test of per-seed rates; "
        "against a reference, a one-sample t-test), Holm-adjusted over the table's "
        "comparisons; – where undefined (every seed alike).",
        "",
    ]
    for (scenario, condition), rows in tables.items():
        out += [
            f"### {scenario}, {condition}",
            "",
        ]
        columns = ["A − B", "seeds", "common episodes", "difference, points [95 % CI]",
                   "p (Holm)", "detectable at 3 / 10 seeds"]  # fmt: skip
        cells = [
            [f"{r['a']} − {r['b']}", r["seeds"], str(r["episodes"]),
             f"{r['diff']:+.1f} [{r['lo']:+.1f}, {r['hi']:+.1f}]", p_value_text(r["p_holm"]),
             f"{_points(r['mdd3'])} / {_points(r['mdd10'])}"]
            for r in rows
        ]  # fmt: skip
        out += [*frames.markdown(frames.table(columns, cells)), ""]
    return out


def p_value_text(value: float) -> str:
    """A p-value as the tables print it: – where undefined, < 0.001, else 3 decimals."""
    if math.isnan(value):
        return "–"
    return "< 0.001" if value < 0.001 else f"{value:.3f}"


def _points(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.1f}"
