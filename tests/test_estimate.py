"""The reproduce estimate (``benchmarks/estimate_reproduce.py``): jobs are priced from the
timed runs, and ``--timed-at`` restricts that to the runs of given commits."""

import csv
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from estimate_reproduce import estimate  # noqa: E402


def _copy_run(finished: Path, root: Path, seed: int, commit: str, slower: float) -> None:
    """The finished run as ``seed``, trained at ``commit``, its training ``slower`` times."""
    folder = root / "runs" / "cut-in" / "per-hrl" / f"seed{seed}"
    shutil.copytree(finished, folder)
    config = json.loads((folder / "config.json").read_text())
    config.update(seed=seed, git_commit=commit, profile="quick")  # not a paper job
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
    _copy_run(finished, tmp_path, 1, "aaaa11112222", slower=1.0)
    _copy_run(finished, tmp_path, 2, "bbbb11112222", slower=10.0)
    fast, fast_notes = estimate("paper", [tmp_path], 2, ("aaaa",))
    slow, _ = estimate("paper", [tmp_path], 2, ("bbbb",))
    both, both_notes = estimate("paper", [tmp_path], 2)
    # the same evaluations; training 10x slower at bbbb: the medians over both lie between
    assert fast < both < slow
    assert slow > 5 * fast
    assert any("every priced job timed there" in n for n in fast_notes)
    assert not any("priced from the runs and evaluations at" in n for n in both_notes)
    # a commit with no runs: every job falls back to the other timings, and says so
    fallback, notes = estimate("paper", [tmp_path], 2, ("cccc",))
    assert fallback == both
    assert any("untimed there, priced from the timings at other commits" in n for n in notes)
