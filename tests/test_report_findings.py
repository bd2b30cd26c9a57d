"""The findings section's words and the validation-curve measures, on cases with known
answers."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rampbench.report.findings import findings_markdown, verdict
from rampbench.report.learning import episodes_to_threshold, validation_auc

CURVE = [{"episode": 100, "success_rate": 50.0}, {"episode": 200, "success_rate": 90.0},
         {"episode": 300, "success_rate": 100.0}]  # fmt: skip


def test_episodes_to_threshold_and_the_validation_auc_by_hand():
    assert episodes_to_threshold(CURVE, 80.0) == 200.0
    assert math.isnan(episodes_to_threshold(CURVE[:1], 80.0))  # never reached
    # trapezoids from (0, 0): 100·25 + 100·70 + 100·95 = 19 000, over 300 episodes
    assert validation_auc(CURVE, 300) == pytest.approx(19000 / 300)
    assert math.isnan(validation_auc([], 300))


def _row(a, b, diff, lo, hi, p, mdd10=4.0):
    return {"a": a, "b": b, "seeds": "5/5", "diff": diff, "lo": lo, "hi": hi, "p_holm": p,
            "mdd10": mdd10}  # fmt: skip


def _claim(text: str, name: str) -> str:
    """The findings' lines under the claim whose name starts with ``name``."""
    return text.split(f"**{name}")[1].split("\n- **")[0]


def _run(label, seed, validation=(), evaluated=()):
    """A finished cut-in run of 300 episodes, as the findings read one."""
    return SimpleNamespace(scenario="cut-in", label=label, seed=seed, done=True,
                           validation=list(validation), evaluated=list(evaluated),
                           config={"episodes": 300})  # fmt: skip


def _read_beside(runs: list, variant: str, claim: str) -> tuple[str, str]:
    """What ``claim`` reads besides an (unresolved) mixture comparison of PER-HRL with
    ``variant``, and the graph attention's claim on the same runs for contrast."""
    tables = {("cut-in", "mixture"): [_row("per-hrl", variant, 1.0, -2.0, 4.0, 0.6)]}
    text = "\n".join(findings_markdown(tables, runs))
    return _claim(text, claim), _claim(text, "the graph attention adds")


def test_a_verdict_needs_the_interval_and_the_seed_level_test():
    assert verdict(_row("x", "y", 5.0, 2.0, 8.0, 0.01)).startswith("higher: +5.0 points")
    assert verdict(_row("x", "y", -5.0, -8.0, -2.0, 0.01)).startswith("lower:")
    interval_only = verdict(_row("x", "y", 5.0, 2.0, 8.0, 0.2))
    assert "not established" in interval_only and "p 0.200" in interval_only
    seeds_only = verdict(_row("x", "y", 1.1, 0.0, 2.3, 0.007))
    assert seeds_only.startswith("higher across seeds (p 0.007, Holm), but the interval")
    assert seeds_only.endswith("+1.1 points [+0.0, +2.3]: not established")
    unresolved = verdict(_row("x", "y", 1.0, -2.0, 4.0, 0.6, mdd10=4.9))
    assert unresolved.startswith("not detectable at this power") and "detect 4.9" in unresolved


def test_findings_state_each_claim_per_scenario_and_count_the_conditions():
    tables = {
        ("cut-in", "mixture"): [_row("per-hrl", "per-hrl+no-gat", 15.2, 8.2, 22.5, 0.01)],
        ("cut-in", "obstacle"): [_row("per-hrl", "per-hrl+no-gat", 20.0, 10.0, 30.0, 0.001)],
        ("cut-in", "platoon"): [_row("per-hrl", "per-hrl+no-gat", -1.0, -9.0, 7.0, 0.8)],
    }
    text = "\n".join(findings_markdown(tables, []))
    gat = _claim(text, "the graph attention adds 0.7–1.6 points")
    assert "cut-in, mixture: higher: +15.2 points [+8.2, +22.5], p 0.010 (Holm)" in gat
    assert "higher in 1, lower in 0, unresolved in 1 of 2" in gat
    robust = _claim(text, "PER-HRL succeeds more often than Robust-HRL")
    assert "not in this grid" in robust
    assert findings_markdown({}, []) == []


def test_the_paper_condition_places_the_papers_gap_against_its_interval():
    """The paper's gaps come from the one of its tables that prints both rows (Table IV
    for cut-out's ablations: 96.8 − 95.2), and the medium comparison says where the gap
    falls; a variant the paper has no row of gets no gap."""
    from rampbench.report.findings import paper_gap
    from rampbench.report.statistics import paper_values

    paper = paper_values()
    assert paper_gap(paper, "cut-out", "per-hrl", "per-hrl+no-gat") == pytest.approx(1.6)
    assert paper_gap(paper, "cut-in", "per-hrl", "robust-hrl") == pytest.approx(2.1)
    assert math.isnan(paper_gap(paper, "cut-in", "per-hrl", "per-hrl+no-v2v"))
    tables = {
        ("cut-out", "mixture"): [_row("per-hrl", "per-hrl+no-gat", 5.5, 1.8, 9.5, 0.02)],
        ("cut-out", "medium"): [_row("per-hrl", "per-hrl+no-gat", 4.0, 2.5, 5.5, 0.01),
                                _row("per-hrl", "per-hrl+no-v2v", 0.3, -1.0, 1.7, 0.5)],
    }  # fmt: skip
    text = "\n".join(findings_markdown(tables, []))
    assert ("cut-out, the paper's condition (medium): higher: +4.0 points [+2.5, +5.5], "
            "p 0.010 (Holm); the paper's gap +1.6, below the interval.") in text  # fmt: skip
    v2v = _claim(text, "V2V improves decisions and reduces collisions")
    assert "not in this grid" in v2v  # no mixture comparison: the claim is not read


def test_precision_gives_the_half_width_and_what_ten_seeds_leave_of_it():
    from rampbench.report.findings import precision
    from rampbench.report.paired import seed_spread

    # per-seed rates 0.5, 0.7, 0.9 on two episodes: SD 20 points; a reference has none
    a = np.array([[1.0, 0.0], [1.0, 0.4], [1.0, 0.8]])
    assert seed_spread(a) == pytest.approx(20.0)
    assert math.isnan(seed_spread(a[:1]))
    mdd10 = 2.8 * math.sqrt((9 + 16) / 10)  # paired.detectable_difference of these spreads
    row = {**_row("x", "y", 5.0, 1.0, 9.0, 0.01, mdd10), "seeds": "3/3", "sd_a": 3.0,
           "sd_b": 4.0}  # fmt: skip
    # 1.96 · sqrt((9 + 16) / 10) = 3.10
    assert precision(row) == ("half-width 4.0 at 3/3 seeds (per-seed SD 3.0 / 4.0 points; "
                              "10 seeds a side: ±3.1 from the seeds alone)")  # fmt: skip
    reference = {**row, "seeds": "3/ref", "sd_b": math.nan, "mdd10": 2.8 * 3.0 / math.sqrt(10)}
    assert "per-seed SD 3.0 points; 10 seeds a side: ±1.9" in precision(reference)
    assert precision({**row, "sd_a": math.nan, "sd_b": math.nan}) == "half-width 4.0 at 3/3 seeds"


def test_the_v2v_claim_reads_collision_rates_paired_like_success():
    """V2V is credited with fewer collisions too: the claim compares the collision rates
    on the mixture and at medium, paired on common episodes, Holm over those two."""

    def run(label, seed, collided):
        rows = [{"seed": e, "outcome": "collision" if e < collided else "success"}
                for e in range(20)]  # fmt: skip
        return _run(label, seed, evaluated=[("mixture", rows), ("medium", rows)])

    runs = [run("per-hrl", s, c) for s, c in enumerate((0, 1, 0))]
    runs += [run("per-hrl+no-v2v", s, c) for s, c in enumerate((8, 10, 12))]
    v2v, gat = _read_beside(runs, "per-hrl+no-v2v", "V2V improves decisions and reduces")
    # 1/60 against 30/60 collided: -48.3 points, three seeds a side, clearly apart
    assert "cut-in, collisions, mixture: lower: -48.3 points" in v2v
    assert "cut-in, collisions, medium: lower: -48.3 points" in v2v
    assert "collisions" not in gat  # only the claim that is about safety reads them


def test_auc_comparison_takes_the_seeds_as_units_with_welchs_test():
    from scipy import stats

    from rampbench.report.learning import auc_comparison

    fast, slow = [60.0, 62.0, 64.0, 66.0, 68.0], [50.0, 52.0, 54.0, 56.0, 58.0]
    row = auc_comparison(fast, slow)
    # equal SDs sqrt(10), five a side: t = 10 / sqrt(10/5 + 10/5) = 5 on 8 df
    assert row["diff"] == pytest.approx(10.0)
    assert row["p"] == pytest.approx(2 * stats.t.sf(5.0, 8))
    assert 5.0 < row["lo"] < 10.0 < row["hi"] < 15.0 and row["seeds"] == "5/5"
    assert auc_comparison(fast, slow[:1]) is None  # one seed has no spread to test


def test_the_replay_claim_compares_learning_speed_over_seeds():
    """Prioritized replay is credited with learning efficiency: the claim reads the runs'
    validation AUCs, PER-HRL against uniform replay, with the seeds as the units."""

    def run(label, seed, rate):
        return _run(label, seed, validation=[{"episode": e, "success_rate": rate}
                                             for e in (100, 200, 300)])  # fmt: skip

    runs = [run("per-hrl", s, r) for s, r in enumerate((90.0, 92.0, 94.0))]
    runs += [run("per-hrl+no-per", s, r) for s, r in enumerate((60.0, 62.0, 64.0))]
    replay, gat = _read_beside(runs, "per-hrl+no-per", "prioritized replay improves")
    # AUC of a flat curve from (0, 0): rate · (1 - 50/300); 30 points apart, times 5/6
    assert "learning speed: validation AUC 76.7 % (75.0–78.3)" in replay
    assert "AUC, A − B over seeds: higher: +25.0 points" in replay
    assert "learning speed" not in gat
