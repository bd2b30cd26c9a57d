"""A run against its retraining (``rampbench verify``) and lean results roots
(``rampbench slim``)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from typer.testing import CliRunner

from rampbench.cli import app
from rampbench.config import PROFILES, EnvSettings
from rampbench.files import file_sha256
from rampbench.resume_state import resume_folder
from rampbench.runs import complete_runs
from rampbench.verification import (
    _kernels,
    keeps_weights,
    recorded_digest,
    slim_root,
    verify_run,
)


def _batch(root):
    """Two seeds of HIDS-DRL (the cheapest learner) trained as one batch, validated and
    evaluated: root/runs/cut-in/hids-drl/seed{0,1}."""
    folders = [root / "runs" / "cut-in" / "hids-drl" / f"seed{s}" for s in (0, 1)]
    results = complete_runs("hids-drl", EnvSettings(scenario="cut-in"), folders, [0, 1],
                            eval_episodes=1, episodes=3, validate_every=2,
                            validate_episodes=1, method_config={"learning_starts": 16})  # fmt: skip
    assert not any(isinstance(r, Exception) for r in results)
    return folders


def _report(root, out):
    """The report's tables from ``root`` (written into ``out``)."""
    from rampbench.report import write_report

    write_report(root, out, {"md", "csv"})
    return {name: (out / name).read_text() for name in ("tables.md", "runs.md", "tables.csv")}


def test_a_batch_seed_verifies_and_a_changed_row_or_digest_does_not(tmp_path):
    seed0, seed1 = _batch(tmp_path)
    config = json.loads((seed1 / "config.json").read_text())
    assert config["seed_batch"] == [0, 1]  # the batch is part of the record
    checks = {c.name: c for c in verify_run(seed1)}
    assert all(c.same for c in checks.values()), checks
    assert set(checks) >= {"train_episodes.csv", "validation.csv", "selection.json", "policy.pt"}

    # a recorded row changed (not a wall time): the retraining tells
    path = seed1 / "train_episodes.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    rows[2]["reward"] = str(float(rows[2]["reward"]) + 1.0)
    rows[1]["wall_time_s"] = "12345"  # the machine's, never compared
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    checks = {c.name: c for c in verify_run(seed1)}
    assert not checks["train_episodes.csv"].same
    assert "row 2, reward" in checks["train_episodes.csv"].detail
    assert checks["policy.pt"].same and checks["selection.json"].same


def test_slim_keeps_the_first_seeds_weights_and_verify_restores_the_others(tmp_path, monkeypatch):
    seed0, seed1 = _batch(tmp_path)
    digest = recorded_digest(seed1)
    before = _report(tmp_path, tmp_path / "before")
    assert (seed0 / "last_policy.pt").exists()
    # resume state a run of an older rampbench kept in its folder, and some left over
    (seed1 / "checkpoint.pt").write_bytes(b"legacy")
    resume_folder(seed0).mkdir(parents=True)
    (resume_folder(seed0) / "checkpoint.pt").write_bytes(b"left over")
    slimmed, kept = slim_root(tmp_path, keep_seeds=1)
    assert slimmed == [seed0, seed1] and kept == []  # both runs' rows compressed
    assert (seed0 / "policy.pt").exists() and not (seed1 / "policy.pt").exists()
    # a finished run resumes nothing: its resume state goes, whatever its seed
    assert not (seed1 / "checkpoint.pt").exists() and not resume_folder(seed0).exists()
    assert not (seed0 / "last_policy.pt").exists()  # unselected weights, never read again
    assert recorded_digest(seed1) == digest  # selection.json's
    for run in (seed0, seed1):
        assert (run / "train_episodes.csv.xz").exists() and not (
            run / "train_episodes.csv"
        ).exists()
        assert (run / "eval_episodes.csv.xz").exists()
    assert _report(tmp_path, tmp_path / "after") == before  # the report reads either form
    assert slim_root(tmp_path, keep_seeds=1) == ([], [])  # nothing left to do

    runner = CliRunner()
    ok = runner.invoke(app, ["verify", "--run", str(seed1)])
    assert ok.exit_code == 0, ok.output
    assert "policy.pt: same" in ok.output
    assert not (seed1 / "policy.pt").exists()  # verifying alone writes nothing

    # both seeds of the batch against one retraining; the left-out weights come back
    from rampbench import seed_batch

    calls = []
    train_seeds = seed_batch.train_seeds
    monkeypatch.setattr(
        seed_batch, "train_seeds", lambda *a, **k: calls.append(a) or train_seeds(*a, **k)
    )
    both = runner.invoke(app, ["verify", "--run", str(seed0), "--run", str(seed1),
                               "--restore-weights"])  # fmt: skip
    assert both.exit_code == 0, both.output
    assert len(calls) == 1 and both.output.count("policy.pt: same") == 2
    assert "weights: kept" in both.output and "weights: policy.pt restored" in both.output
    assert file_sha256(seed1 / "policy.pt") == digest
    assert _report(tmp_path, tmp_path / "restored") == before

    (seed1 / "policy.pt").unlink()
    selection = json.loads((seed1 / "selection.json").read_text())
    selection["policy_sha256"] = "0" * 64
    (seed1 / "selection.json").write_text(json.dumps(selection))
    bad = runner.invoke(app, ["verify", "--run", str(seed1), "--restore-weights"])
    assert bad.exit_code == 1 and "policy.pt: DIFFERS" in bad.output
    assert not (seed1 / "policy.pt").exists()  # weights that do not check stay out


def test_slim_keeps_the_weights_that_fit_a_configurations_budget(tmp_path):
    seed0, seed1 = _batch(tmp_path)
    size = (seed1 / "policy.pt").stat().st_size
    digest = recorded_digest(seed1)
    for run in (seed0, seed1):  # as PER-HRL's cut-in runs keep them for Fig. 5
        (run / "traces").mkdir()
        (run / "traces" / "seed10000_ego.csv.gz").write_bytes(b"")
    # two seeds' files do not fit: seed 1 keeps its digest, seed 0 its weights (any size)
    slim_root(tmp_path, keep_seeds=3, weights_budget_mb=1.5 * size / 1e6)
    assert (seed0 / "policy.pt").exists() and not (seed1 / "policy.pt").exists()
    assert recorded_digest(seed1) == digest
    # a full folder keeps its traces; a run reduced to its record does not
    assert (seed0 / "traces").is_dir() and not (seed1 / "traces").exists()
    # the rule per seed: below keep_seeds and within the budget with the seeds before it
    assert keeps_weights(0, 10**9, keep_seeds=3, budget_mb=1.0)
    assert keeps_weights(2, 10**6, keep_seeds=3, budget_mb=3.0)
    assert not keeps_weights(2, 10**6 + 1, keep_seeds=3, budget_mb=3.0)
    assert not keeps_weights(3, 1, keep_seeds=3, budget_mb=3.0)
    assert keeps_weights(2, 10**9, keep_seeds=3, budget_mb=None)


def test_the_paper_grids_budget_keeps_what_results_paper_keeps():
    """Robust-HRL's seeds 1-2 (2.9 MB a file) past the paper grid's budget, every other
    configuration's seeds 0-2 within it (their committed files' sizes)."""
    paper = PROFILES["paper"]
    root = Path(__file__).resolve().parents[1] / "results" / "paper" / "runs"
    weights = sorted(root.glob("*/*/seed0/policy.pt"))
    assert weights, "results/paper keeps seed 0's weights"
    for policy in weights:
        run = policy.parent.parent
        kept = [s for s in range(paper.weights_seeds or 0)
                if keeps_weights(s, policy.stat().st_size, paper.weights_seeds or 0,
                                 paper.weights_budget_mb)]  # fmt: skip
        on_disk = [s for s in range(paper.weights_seeds or 0)
                   if (run / f"seed{s}" / "policy.pt").exists()]  # fmt: skip
        if run.name == "robust-hrl":
            assert kept == [0], run
        # the extra variants' seeds 1-2 were slimmed before the rule: fewer, never more
        assert set(on_disk) <= set(kept), run
        for seed in run.glob("seed*"):  # traces only where the weights are
            assert (seed / "policy.pt").exists() or not (seed / "traces").exists(), seed


def test_slim_keeps_the_weights_a_condition_still_needs(tmp_path):
    seed0, seed1 = _batch(tmp_path)
    config = json.loads((seed1 / "config.json").read_text())
    config["profile"] = "paper"  # a profile whose runs are evaluated under every condition
    (seed1 / "config.json").write_text(json.dumps(config))
    slimmed, kept = slim_root(tmp_path, keep_seeds=1)
    assert slimmed == [seed0] and kept[0][0] == seed1 and "conditions to evaluate" in kept[0][1]
    assert (seed1 / "policy.pt").exists() and (seed1 / "train_episodes.csv").exists()
    assert (seed1 / "last_policy.pt").exists()  # left as it is


def test_a_digest_recorded_before_3f0a884_still_checks(tmp_path):
    """A policy file written before 3f0a884 held each module's state_dict as torch gives
    it (same weights, other bytes): its recorded digest still verifies a retraining."""
    from rampbench.verification import _legacy_digest

    _, seed1 = _batch(tmp_path)
    legacy = _legacy_digest(seed1)
    assert legacy != recorded_digest(seed1)
    selection = json.loads((seed1 / "selection.json").read_text())
    selection["policy_sha256"] = legacy
    (seed1 / "selection.json").write_text(json.dumps(selection))
    for name in ("policy.pt", "last_policy.pt"):
        (seed1 / name).unlink()
    checks = {c.name: c for c in verify_run(seed1)}
    assert checks["policy.pt"].same and "before 3f0a884" in checks["policy.pt"].detail


def test_a_run_slimmed_before_the_four_digit_rows_still_verifies(tmp_path, monkeypatch):
    """Runs committed before rows kept four significant digits hold more digits, gzip-
    compressed: a retraining now (four digits) matches them value by value, and a
    changed value still tells."""
    import gzip

    from rampbench import files

    digits = files.ROW_DIGITS
    monkeypatch.setattr(files, "ROW_DIGITS", 8)  # the recording code kept more digits
    _, seed1 = _batch(tmp_path)
    monkeypatch.setattr(files, "ROW_DIGITS", digits)
    recorded = (seed1 / "train_episodes.csv").read_text().split("\n")[1].split(",")
    assert any(len(c.strip("-").replace(".", "").lstrip("0")) > digits for c in recorded)
    for name in ("train_episodes.csv", "validation.csv"):
        rows = (seed1 / name).read_bytes()
        (seed1 / f"{name}.gz").write_bytes(gzip.compress(rows, mtime=0))
        (seed1 / name).unlink()
    checks = {c.name: c for c in verify_run(seed1)}
    assert all(c.same for c in checks.values()), checks

    rows = list(csv.DictReader(io.StringIO(gzip.decompress(
        (seed1 / "train_episodes.csv.gz").read_bytes()).decode())))  # fmt: skip
    rows[1]["mean_speed_kmh"] = str(float(rows[1]["mean_speed_kmh"]) * 1.001)
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    (seed1 / "train_episodes.csv.gz").write_bytes(gzip.compress(text.getvalue().encode()))
    checks = {c.name: c for c in verify_run(seed1)}
    assert not checks["train_episodes.csv"].same
    assert "row 1, mean_speed_kmh" in checks["train_episodes.csv"].detail


def test_a_run_trained_under_other_cpu_kernels_gets_a_kernels_note() -> None:
    """Another instruction set trains to other floats: verify says so beside a mismatch
    (a note, not a judgement), and says nothing when the kernels are the same."""
    import torch

    now = torch.backends.cpu.get_cpu_capability()
    assert _kernels({"versions": {"torch_cpu_capability": now}}) == []
    other = _kernels({"versions": {"torch_cpu_capability": "AVX512"}})
    unrecorded = _kernels({"versions": {}})
    if now != "AVX512":
        assert [c.name for c in other] == ["kernels"] and "AVX512" in other[0].detail
    assert [c.name for c in unrecorded] == ["kernels"] and "unrecorded" in unrecorded[0].detail
