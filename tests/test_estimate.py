"""The reproduce estimate (``benchmarks/estimate_reproduce.py``): jobs are priced from the
timed runs, and ``--timed-at`` restricts that to the runs of given commits."""

import csv
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from estimate_reproduce import estimate, price_grid  # noqa: E402


def _copy_run(
    finished: Path, root: Path, seed: int, commit: str, slower: float, variant: str = ""
) -> None:
    """The finished run as ``seed``, trained at ``commit``, its training ``slower`` times."""
    label = f"per-hrl+{variant}" if variant else "per-hrl"
    folder = root / "runs" / "cut-in" / label / f"seed{seed}"
    shutil.copytree(finished, folder)
    config = json.loads((folder / "config.json").read_text())
    config.update(seed=seed, git_commit=commit, profile="quick", variant=variant)
    (folder / "config.json").write_text(json.dumps(config))
    path = folder / "train_episodes.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        row["episode_time_s"] = str(float(row["episode_time_s"]) * slower)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def test_timed_at_prices_from_the_given_commits_and_names_the_rest(finished, tmp_path):
    alone = tmp_path / "alone"
    _copy_run(finished, alone, 1, "aaaa11112222", slower=1.0)
    root = tmp_path / "both"
    _copy_run(finished, root, 1, "aaaa11112222", slower=1.0)
    _copy_run(finished, root, 2, "bbbb11112222", slower=10.0)
    fast, fast_notes = estimate("paper", [root], 2, ("aaaa",))
    slow, _ = estimate("paper", [root], 2, ("bbbb",))
    both, both_notes = estimate("paper", [root], 2)
    # the same evaluations; training 10x slower at bbbb: the medians over both lie between
    assert fast < both < slow
    job = "train cut-in per-hrl seed0"
    at_a = {j.label(): s for j, s in price_grid("paper", [root], ("aaaa",))[0]}
    at_b = {j.label(): s for j, s in price_grid("paper", [root], ("bbbb",))[0]}
    assert at_b[job] > 3 * at_a[job]  # its learning episodes priced 10x, its greedy ones not
    # at aaaa, PER-HRL's jobs cost what the aaaa run alone says
    assert at_a[job] == {j.label(): s for j, s in price_grid("paper", [alone])[0]}[job]
    assert any("priced from the runs and evaluations at aaaa" in n for n in fast_notes)
    assert not any("priced from the runs and evaluations at" in n for n in both_notes)
    # a commit with no runs: every job falls back to the other timings, and says so
    fallback, notes = estimate("paper", [root], 2, ("cccc",))
    assert fallback == both
    assert any("untimed there, priced from the timings at other commits" in n for n in notes)


def test_timed_at_prices_an_ablation_by_its_own_timing_first(finished, tmp_path):
    _copy_run(finished, tmp_path, 1, "aaaa11112222", slower=1.0)
    _copy_run(finished, tmp_path, 1, "bbbb11112222", slower=10.0, variant="no-gat")
    _, notes = estimate("paper", [tmp_path], 2, ("aaaa",))
    # no-gat was timed at bbbb only: priced from that, not as the full method at aaaa
    assert not any("per-hrl+no-gat on cut-in: not timed" in n for n in notes)
    assert any("untimed there" in n for n in notes)
    # without the restriction it is timed (its own run), so no guess either
    _, notes = estimate("paper", [tmp_path], 2)
    assert not any("per-hrl+no-gat on cut-in: not timed" in n for n in notes)
