"""Aggregates over training seeds and conditions with rliable (Agarwal et al., "Deep
Reinforcement Learning at the Edge of the Statistical Precipice", NeurIPS 2021): per
scenario, each trained configuration's success over the named conditions (a run ×
condition score matrix, success rate in [0, 1]) summarised by its mean and IQM with
stratified-bootstrap 95 % intervals (runs resampled within each condition), and the
probability that the full method beats each of its variants, with its interval; and
the performance profiles as a figure.

The mixture is left out of the tasks: it is a weighted draw of the named conditions,
so it would count them twice. A configuration enters when at least two of its seeds
have every condition evaluated; bootstrap draws use a fixed random state, so the
section regenerates byte for byte. rliable's bootstrap calls its statistic once per
draw, so the statistics it is given are rliable's own computed in one step over the
conditions and thresholds (:func:`probability_of_improvement`: one
``scipy.stats.mannwhitneyu`` call along the conditions' axis; :func:`score_distribution`):
the same floats in a fraction of the time.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from rampbench.report import frames
from rampbench.report.folders import Run
from rampbench.scenarios.conditions import condition_names

RESAMPLES = 2000
RANDOM_STATE = 0


def score_matrices(runs: list[Run], scenario: str) -> tuple[list[str], dict[str, np.ndarray]]:
    """(conditions, label -> seeds × conditions success rates in [0, 1]) of the trained
    configurations with two or more seeds evaluated under every named condition."""
    tasks = [c for c in condition_names() if c != "mixture"]
    per_label: dict[str, list[list[float]]] = {}
    for run in sorted(runs, key=lambda r: (r.label, r.seed)):
        if run.scenario != scenario:
            continue
        evaluations = dict(run.evaluated)
        if not all(evaluations.get(c) for c in tasks):
            continue
        row = [float(np.mean([x["outcome"] == "success" for x in evaluations[c]])) for c in tasks]
        per_label.setdefault(run.label, []).append(row)
    return tasks, {k: np.array(v) for k, v in per_label.items() if len(v) >= 2}


@contextmanager
def _seeded_global_generator() -> Iterator[None]:
    """rliable reproducible: its stratified bootstrap draws from numpy's global generator
    (rliable 1.2 passes ``random_state`` on, but its ``update_indices`` calls
    ``np.random.choice``), so the global state is seeded for the call and put back after
    it; arch's notice that ``random_state`` is deprecated is silenced with it."""
    saved = np.random.get_state()
    np.random.seed(RANDOM_STATE)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(saved)


def _estimates(scores: dict, func) -> tuple[dict, dict]:
    from rliable import library as rly

    with _seeded_global_generator():
        return rly.get_interval_estimates(scores, func, reps=RESAMPLES)


def aggregate_estimates(scores: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """label -> [[mean, lo, hi], [IQM, lo, hi]] of its runs × conditions matrix."""
    from rliable import metrics as rlm

    point, interval = _estimates(
        scores, lambda x: np.array([rlm.aggregate_mean(x), rlm.aggregate_iqm(x)])
    )
    return {k: np.column_stack([point[k], interval[k][0], interval[k][1]]) for k in scores}


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> np.floating:
    """rliable's ``metrics.probability_of_improvement`` of two runs × conditions matrices,
    the same float: per condition the Mann-Whitney U of X over Y / (n k), 0.5 where both
    columns are equal, then the mean over conditions. rliable calls
    ``scipy.stats.mannwhitneyu`` once per condition; one call over the conditions' axis
    gives each U, and the bootstrap calls this once per draw."""
    from scipy.stats import mannwhitneyu

    u = mannwhitneyu(scores_x, scores_y, alternative="greater", axis=0).statistic
    per_task = np.asarray(u, dtype=float) / (len(scores_x) * len(scores_y))
    if scores_x.shape == scores_y.shape:
        per_task[(scores_x == scores_y).all(axis=0)] = 0.5
    return np.mean(per_task)


def score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The fraction of runs × conditions above each τ: rliable's profile function
    (``library.run_score_deviation`` at each τ), every τ in one comparison."""
    return (scores[..., None] > taus).mean(axis=(0, 1))


def improvement_estimates(
    pairs: dict[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, tuple[float, float, float]]:
    """name -> P(X > Y) averaged over conditions, and its interval, for (X, Y) pairs."""
    point, interval = _estimates(pairs, probability_of_improvement)
    return {
        k: (float(point[k]), float(np.ravel(interval[k])[0]), float(np.ravel(interval[k])[1]))
        for k in pairs
    }


def aggregates_markdown(runs: list[Run]) -> list[str]:
    """The section: per scenario, mean and IQM over the named conditions, and the
    probability of improvement of each full method over its variants."""
    out: list[str] = []
    for scenario in sorted({r.scenario for r in runs}):
        tasks, scores = score_matrices(runs, scenario)
        if not scores:
            continue
        if not out:
            out += [
                "## Aggregates over seeds and conditions (rliable)",
                "",
                "Each run's success rate under each named condition (the mixture left out: it "
                "draws from them) as a runs × conditions matrix; mean and interquartile mean "
                "over it with 95 % stratified-bootstrap intervals (runs resampled within each "
                f"condition, {RESAMPLES} draws), and P(full method > variant): the chance "
                "that a run of the full method beats a run of the variant on a condition, "
                "averaged over the conditions, with its interval. `rliable` "
                "(Agarwal et al., 2021) draws every interval; its probability of improvement "
                "(scipy's Mann-Whitney U) and profile fractions are computed here over all "
                "conditions at once, the same floats as its own functions give.",
                "",
            ]
        estimates = aggregate_estimates(scores)
        out += [
            f"### {scenario}: {len(tasks)} conditions",
            "",
        ]
        cells = []
        for label in sorted(scores):
            (m, m_lo, m_hi), (q, q_lo, q_hi) = 100 * estimates[label]
            cells.append([label, str(len(scores[label])), f"{m:.1f} [{m_lo:.1f}, {m_hi:.1f}]",
                          f"{q:.1f} [{q_lo:.1f}, {q_hi:.1f}]"])  # fmt: skip
        columns = ["configuration", "runs", "mean success % [95 % CI]", "IQM success % [95 % CI]"]
        out += frames.markdown(frames.table(columns, cells))
        pairs = {
            f"{label.split('+')[0]} > {label}": (scores[label.split("+")[0]], scores[label])
            for label in sorted(scores)
            if "+" in label and label.split("+")[0] in scores
        }
        if pairs:
            cells = [[name, f"{p:.2f} [{lo:.2f}, {hi:.2f}]"]
                     for name, (p, lo, hi) in improvement_estimates(pairs).items()]  # fmt: skip
            out += ["", *frames.markdown(frames.table(["comparison", "P(improvement) [95 % CI]"],
                                                      cells))]  # fmt: skip
        out.append("")
    return out


def performance_profiles(runs: list[Run], figures: Path) -> list[Path]:
    """Per scenario with aggregates, the performance profile figure: the fraction of
    runs × conditions whose success exceeds τ, for τ from 0 to 1, with rliable's
    stratified-bootstrap 95 % band (``performance_profile_<scenario>.png``)."""
    from rliable import library as rly

    from rampbench.report.figures import pyplot, save_png

    written = []
    taus = np.linspace(0.0, 1.0, 101)
    for scenario in sorted({r.scenario for r in runs}):
        tasks, scores = score_matrices(runs, scenario)
        if not scores:
            continue
        with _seeded_global_generator():
            profiles, bands = rly.create_performance_profile(
                scores, taus, custom_profile_func=score_distribution, reps=RESAMPLES
            )
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6.0, 3.6))
        for label in sorted(scores):
            line = ax.plot(taus, profiles[label], label=f"{label} ({len(scores[label])} runs)")
            ax.fill_between(taus, bands[label][0], bands[label][1], alpha=0.2,
                            color=line[0].get_color(), linewidth=0)  # fmt: skip
        ax.set_xlabel("success rate τ under a condition")
        ax.set_ylabel("fraction of runs × conditions > τ")
        ax.set_title(f"{scenario}: performance profiles over {len(tasks)} conditions")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=8, loc="lower left")
        fig.tight_layout()
        path = figures / f"performance_profile_{scenario}.png"
        save_png(fig, path)
        plt.close(fig)
        written.append(path)
    return written
