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
    finished: Path,
    root: Path,
    seed: int,
    commit: str,
    slower: float,
    variant: str = "",
    batch: list[int] | None = None,
) -> None:
    """The finished run as ``seed``, trained at ``commit`` (in the seed batch ``batch``),
    its training ``slower`` times."""
    label = f"per-hrl+{variant}" if variant else "per-hrl"
    folder = root / "runs" / "cut-in" / label / f"seed{seed}"
    shutil.copytree(finished, folder)
    config = json.loads((folder / "config.json").read_text())
    config.update(seed=seed, git_commit=commit, profile="quick", variant=variant,
                  seed_batch=batch or [seed])  # fmt: skip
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
    fast, fast_notes = estimate("paper", [root], 2, ("aaaa",), seed_batch=1)
    slow, _ = estimate("paper", [root], 2, ("bbbb",), seed_batch=1)
    both, both_notes = estimate("paper", [root], 2, seed_batch=1)
    # the same evaluations; training 10x slower at bbbb: the medians over both lie between
    assert fast < both < slow
    job = "train cut-in per-hrl seed0"
    at_a = {j.label(): s for j, s in price_grid("paper", [root], ("aaaa",), 1)[0]}
    at_b = {j.label(): s for j, s in price_grid("paper", [root], ("bbbb",), 1)[0]}
    assert at_b[job] > 3 * at_a[job]  # its learning episodes priced 10x, its greedy ones not
    # at aaaa, PER-HRL's jobs cost what the aaaa run alone says
    assert at_a[job] == {j.label(): s for j, s in price_grid("paper", [alone], None, 1)[0]}[job]
    assert any("priced from the runs and evaluations at aaaa" in n for n in fast_notes)
    assert not any("priced from the runs and evaluations at" in n for n in both_notes)
    # a commit with no runs: every job falls back to the other timings, and says so
    fallback, notes = estimate("paper", [root], 2, ("cccc",), seed_batch=1)
    assert fallback == both
    assert any("untimed there, priced from the timings at other commits" in n for n in notes)


def test_timed_at_prices_an_ablation_by_its_own_timing_first(finished, tmp_path):
    _copy_run(finished, tmp_path, 1, "aaaa11112222", slower=1.0)
    _copy_run(finished, tmp_path, 1, "bbbb11112222", slower=10.0, variant="no-gat")
    _, notes = estimate("paper", [tmp_path], 2, ("aaaa",), seed_batch=1)
    # no-gat was timed at bbbb only: priced from that, not as the full method at aaaa
    assert not any("per-hrl+no-gat on cut-in: not timed" in n for n in notes)
    assert any("untimed there" in n for n in notes)
    # without the restriction it is timed (its own run), so no guess either
    _, notes = estimate("paper", [tmp_path], 2, seed_batch=1)
    assert not any("per-hrl+no-gat on cut-in: not timed" in n for n in notes)


def test_a_seed_batch_is_priced_from_runs_trained_in_batches_of_its_size(finished, tmp_path):
    """A batched run's episode times are its batch's: a seed's share is a tenth of them in
    a batch of ten. A configuration timed alone prices a batch as its seeds alone, and
    says so."""
    alone, batched = tmp_path / "alone", tmp_path / "batched"
    _copy_run(finished, alone, 1, "aaaa11112222", slower=1.0)
    _copy_run(finished, batched, 1, "aaaa11112222", slower=1.0, batch=list(range(10)))
    job = "train cut-in per-hrl seeds 0,1,2,3,4,5,6,7,8,9"
    from_alone, notes = price_grid("paper", [alone], None, 10)[:2]
    from_batch, batch_notes = price_grid("paper", [batched], None, 10)[:2]
    price_alone = {j.label(): s for j, s in from_alone}[job]
    price_batch = {j.label(): s for j, s in from_batch}[job]
    assert price_batch < price_alone
    assert any("per-hrl on cut-in: not timed in batches of 10; priced from batches of 1" in n
               for n in notes)  # fmt: skip
    assert not any("not timed in batches" in n and "per-hrl on cut-in" in n for n in batch_notes)
    # only the learning part is shared: priced from greedy episodes alone, both agree
    seeds_greedy = {j.label(): s for j, s in from_alone if j.label().startswith("evaluate")}
    assert seeds_greedy == {j.label(): s for j, s in from_batch if j.label().startswith("evaluate")}


def test_the_floors_price_every_decision_and_the_greedy_ones_at_their_own_cost(
    finished, tmp_path, monkeypatch
):
    """Bare stepping at 500 decisions/s and every learned policy's greedy decisions at
    50: the floor with acting adds exactly the greedy decisions' extra 18 ms each."""
    import estimate_reproduce
    import training_speed

    from rampbench.config import PROFILES
    from rampbench.jobs import ConditionJob, EvalJob, reproduce_grid

    _copy_run(finished, tmp_path, 0, "aaaaaaa", 1.0)
    monkeypatch.setattr(training_speed, "bare", lambda scenario, episodes, seed: 500.0)
    monkeypatch.setattr(estimate_reproduce, "greedy_rate", lambda *a, **k: 50.0)
    per_episode = estimate_reproduce.decisions_per_episode([tmp_path])["cut-in"]
    p = PROFILES["quick"]
    decisions = greedy = 0.0
    for job in reproduce_grid("quick"):
        if job.scenario != "cut-in":
            continue
        g = job.episodes if isinstance(job, EvalJob | ConditionJob) else 0
        t = 0 if g else job.episodes
        g = g or estimate_reproduce.greedy_episodes(job, p)
        decisions += (t + g) * per_episode
        greedy += 0 if isinstance(job, EvalJob) else g * per_episode
    alone, with_acting = estimate_reproduce.simulation_floor("quick", [tmp_path], 2, 1)
    hours = decisions / 500 / 3600 / 2
    assert f"**{hours:.1f} h**" in alone
    assert f"**{hours + greedy * 0.018 / 3600 / 2:.1f} h**" in with_acting
    assert greedy * 0.018 / 3600 / 2 > 0.1  # the two lines differ at their precision


def test_the_grid_is_priced_in_each_methods_own_batches(finished, tmp_path):
    """Without --seed-batch the estimate prices the batches `make reproduce` trains: the
    paper profile's fives, Robust-HRL's single seeds; with it, every method's alike."""
    _copy_run(finished, tmp_path, 1, "aaaa11112222", slower=1.0)
    priced, notes, _ = price_grid("paper", [tmp_path], None, None)
    assert "train cut-in per-hrl seeds 0,1,2,3,4" in [j.label() for j, _ in priced]
    # Robust-HRL has no timed run here: its jobs are named as untimed
    assert "no timing for train cut-in robust-hrl seed7" in notes
    assert not any("robust-hrl seeds" in n for n in notes)
    _, notes, _ = price_grid("paper", [tmp_path], None, 5)
    assert "no timing for train cut-in robust-hrl seeds 5,6,7,8,9" in notes
