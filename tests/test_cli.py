"""The command line: JSON contract, run output, errors."""

import json
import subprocess
import sys

import pytest


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "rampbench.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_evaluate_json_contract(tmp_path):
    out = tmp_path / "run"
    r = run(
        "evaluate", "--method", "rule-based", "--scenario", "cut-in", "--episodes", "2",
        "--seed", "10000", "--json", "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    for key in (
        "method", "scenario", "variant", "episodes", "success_rate", "collision_rate",
        "timeout_rate", "speed_impact_kmh", "mean_speed_kmh", "lane_changes_per_episode",
    ):  # fmt: skip
        assert key in summary
    assert summary["episodes"] == 2 and summary["method"] == "rule-based"
    assert 0 <= summary["success_rate"] <= 100
    lines = (out / "eval_episodes.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("episode,seed,outcome")
    assert (out / "traces" / "seed10000_ego.csv.gz").exists()
    # nothing existing is overwritten
    again = run("evaluate", "--method", "random", "--scenario", "cut-in", "--episodes", "1",
                "--out", str(out))  # fmt: skip
    assert again.returncode == 2 and "exists" in again.stderr


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--method", "nope", "--scenario", "cut-in"], "unknown method"),
        (["--method", "random", "--scenario", "merge"], "unknown scenario"),
        (["--method", "random", "--scenario", "cut-in", "--episodes", "0"], "episodes"),
        (["--method", "random", "--scenario", "cut-in", "--density", "jam"], "density"),
        (["--method", "random", "--scenario", "cut-in", "--sensing", "lidar"], "sensing"),
        (["--method", "random", "--scenario", "cut-in", "--episodes", "x"], "episodes"),
        (
            ["--method", "rule-based", "--scenario", "cut-in", "--variant", "nope"],
            "unknown variant",
        ),
        (
            ["--method", "rule-based", "--scenario", "cut-in", "--variant", "no-gat"],
            "does not apply",
        ),
        (
            ["--method", "rule-based", "--scenario", "cut-in", "--variant", "lr-x2"],
            "no learning rate",
        ),
        (["--run", "x", "--variant", "no-gat"], "a run folder has its own"),
    ],
)
def test_errors_are_one_line_exit_2(args, needle):
    r = run("evaluate", *args)
    assert r.returncode == 2
    assert needle in r.stderr
    assert "Traceback" not in r.stderr


def test_unwritable_out_is_a_clean_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = run("evaluate", "--method", "random", "--scenario", "cut-in", "--episodes", "1",
            "--out", str(blocker / "sub"))  # fmt: skip
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_list_shows_methods_with_descriptions():
    r = run("list")
    assert r.returncode == 0
    for name in ("random", "rule-based", "cut-in", "cut-out", "kalman", "onboard", "paper"):
        assert name in r.stdout


def test_report_writes_tables_and_figures(tmp_path):
    from pathlib import Path

    fixtures = Path(__file__).parent / "fixtures"
    out = tmp_path / "out"
    r = run("report", "--runs", "report", "--out", str(out), cwd=fixtures)
    assert r.returncode == 0, r.stderr
    for name in ("tables.md", "tables.csv", "tables.tex", "runs.md", "reference.md"):
        assert (out / name).read_bytes() == (fixtures / "report" / name).read_bytes(), name
    for name in ("learning_curves.png", "outcomes.png", "fig2_safety_field.png"):
        assert (out / "figures" / name).stat().st_size > 1000
    bad = run("report", "--root", "report", "--format", "pdf", "--out", str(out), cwd=fixtures)
    assert bad.returncode == 2 and "unknown format pdf" in bad.stderr


def test_reproduce_runs_its_grid_reports_and_logs_each_invocation(tmp_path, monkeypatch, capsys):
    """`rampbench reproduce` on a two-job grid, twice: the second finds everything done
    and says so in one line."""
    import rampbench.jobs
    from rampbench.cli import reproduce
    from rampbench.jobs import EvalJob, TrainJob

    grid = [EvalJob("cut-in", "rule-based", "medium", 1),
            TrainJob("cut-in", "per-hrl", "", 0, 1, 1, "smoke")]  # fmt: skip
    monkeypatch.setattr(rampbench.jobs, "reproduce_grid", lambda profile, n=None: grid)
    logs = []
    for _ in range(2):
        reproduce(profile="smoke", workers=1, backend="local", address=None, out_dir=tmp_path,
                  reference_episodes=None)  # fmt: skip
        logs.append(capsys.readouterr().err)
    assert (tmp_path / "tables.md").exists()
    assert "train cut-in per-hrl seed0: ok" in logs[0] and "skipped" not in logs[0]
    assert "2 jobs already complete: skipped" in logs[1] and ": ok" not in logs[1]
    first, second = json.loads((tmp_path / "reproduce.json").read_text())
    assert (first["jobs"], first["ran"], first["failed"]) == (2, 2, 0)
    assert (second["ran"], second["skipped"]) == (0, 2)
    # (wall times are not compared with each other: with the compiled core both
    # invocations are mostly the report, and the second can take as long as the first;
    # each is measured, so each is above zero)
    assert first["profile"] == second["profile"] == "smoke"
    assert first["wall_time_s"] > 0 and second["wall_time_s"] > 0
    assert first["finished"] and second["finished"]
    assert not list(tmp_path.rglob(".gitignore"))  # what finished is visible to git


def test_reproduce_stopped_part_way_logs_what_it_ran(tmp_path, monkeypatch):
    """The log entry is written after each job: an invocation stopped after its jobs
    (here in its report) still counts them and their wall time, marked unfinished."""
    import rampbench.cli.training
    import rampbench.jobs
    from rampbench.cli import reproduce
    from rampbench.jobs import EvalJob

    grid = [EvalJob("cut-in", "rule-based", "medium", 1), EvalJob("cut-in", "random", "low", 1)]
    monkeypatch.setattr(rampbench.jobs, "reproduce_grid", lambda profile, n=None: grid)

    def stopped(**_):
        raise KeyboardInterrupt

    monkeypatch.setattr(rampbench.cli.training, "report", stopped)
    with pytest.raises(KeyboardInterrupt):
        reproduce(profile="smoke", workers=1, backend="local", address=None, out_dir=tmp_path,
                  reference_episodes=None)  # fmt: skip
    [entry] = json.loads((tmp_path / "reproduce.json").read_text())
    assert (entry["ran"], entry["failed"], entry["finished"]) == (2, 0, False)
    assert entry["wall_time_s"] > 0 and entry["seed_batch"] == 10
    assert entry["method_seed_batch"] == {}


def _jobs_reproduce_starts(monkeypatch) -> list[list[str]]:
    """What each ``reproduce`` call would run (its jobs' labels), with nothing run and no
    report written."""
    import rampbench.cli.training

    started: list[list[str]] = []
    monkeypatch.setattr(
        rampbench.cli.training,
        "run_grid",
        lambda jobs, *a, **k: started.append([j.label() for j in jobs]) or [],
    )
    monkeypatch.setattr(rampbench.cli.training, "report", lambda **_: None)
    return started


def test_reproduce_batches_each_method_as_its_profile_says(tmp_path, monkeypatch):
    """A method with its own batch size in the profile trains in batches of that size;
    --seed-batch sets every method's, and the log records what was used."""
    import rampbench.cli.training
    import rampbench.jobs
    from rampbench.cli import reproduce
    from rampbench.config import PROFILES

    grid = rampbench.jobs.training_grid(["cut-in"], ["per-hrl", "robust-hrl"], [""], [0, 1],
                                        "smoke")  # fmt: skip
    smoke = PROFILES["smoke"].model_copy(update={"method_seed_batch": {"robust-hrl": 1}})
    monkeypatch.setitem(PROFILES, "smoke", smoke)
    monkeypatch.setattr(rampbench.jobs, "reproduce_grid", lambda profile, n=None: grid)
    started = _jobs_reproduce_starts(monkeypatch)
    for seed_batch in (None, 2):
        reproduce(profile="smoke", workers=1, backend="local", address=None, out_dir=tmp_path,
                  reference_episodes=None, seed_batch=seed_batch)  # fmt: skip
    assert started == [
        ["train cut-in per-hrl seeds 0,1", "train cut-in robust-hrl seed0",
         "train cut-in robust-hrl seed1"],
        ["train cut-in per-hrl seeds 0,1", "train cut-in robust-hrl seeds 0,1"],
    ]  # fmt: skip
    first, second = json.loads((tmp_path / "reproduce.json").read_text())
    assert first["method_seed_batch"] == {"robust-hrl": 1} and first["seed_batch"] == 10
    assert second["method_seed_batch"] == {} and second["seed_batch"] == 2


def test_reproduce_runs_a_part_of_the_grid_and_logs_it(tmp_path, monkeypatch):
    """--only / --seeds run the named runs' jobs and record what was asked; an unknown
    configuration is refused."""
    from rampbench.cli import reproduce

    started = _jobs_reproduce_starts(monkeypatch)
    reproduce(profile="paper", workers=1, backend="local", address=None, out_dir=tmp_path,
              reference_episodes=None, seed_batch=None, only="robust-hrl", seeds="2")  # fmt: skip
    (labels,) = started
    assert labels[:2] == ["train cut-in robust-hrl seed2", "train cut-out robust-hrl seed2"]
    assert len(labels) == 20 and all("robust-hrl seed2" in label for label in labels)
    (entry,) = json.loads((tmp_path / "reproduce.json").read_text())
    assert entry["only"] == ["robust-hrl"] and entry["seeds"] == [2]
    r = run("reproduce", "--profile", "paper", "--only", "robust", "--out", str(tmp_path))
    assert r.returncode == 2 and "unknown configuration 'robust'" in r.stderr
    assert "per-hrl+no-gat" in r.stderr


def test_evaluate_applies_a_variant_to_a_reference_method():
    r = run("evaluate", "--method", "rule-based", "--scenario", "cut-in", "--variant",
            "no-kalman", "--episodes", "1", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["variant"] == "no-kalman" and summary["sensing"] == "raw"


def test_evaluate_out_restarts_what_an_interrupted_evaluation_left(tmp_path):
    """Rows without a summary (an evaluation interrupted after its rows were renamed into
    place, or a killed one's temporary file) start again; a finished evaluation is never
    written over. (The defect: the partial rows were refused like a finished run.)"""
    from typer.testing import CliRunner

    from rampbench.cli import app

    runner = CliRunner()
    out = tmp_path / "eval"
    out.mkdir()
    (out / "eval_episodes.csv").write_text("episode,seed,outcome\n0,10000,success\n")
    (out / "eval_episodes.csv.tmp").write_text("episode,seed\n0,")
    args = ["evaluate", "--method", "random", "--scenario", "cut-in", "--episodes", "2",
            "--out", str(out)]  # fmt: skip
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert len((out / "eval_episodes.csv").read_text().splitlines()) == 1 + 2
    assert not list(out.glob("*.tmp"))
    summary = (out / "eval_summary.json").read_bytes()
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "eval_summary.json exists" in again.output
    assert (out / "eval_summary.json").read_bytes() == summary


def test_train_on_the_job_grid_honours_every_option_of_a_single_run(tmp_path):
    """`train --workers 2` (the job grid) takes the single-run options: density, obstacle,
    checkpoint interval, validation, --no-evaluate, and --resume's absence (an unfinished
    folder is refused with one line, exit 2, as without --workers). The defect: they were
    ignored, and density / obstacle refused."""
    args = ["train", "--method", "per-hrl", "--scenario", "cut-in", "--profile", "smoke",
            "--episodes", "2", "--seeds", "0", "--density", "low", "--obstacle",
            "--checkpoint-every", "1", "--validate-every", "1", "--validate-episodes", "1",
            "--no-evaluate", "--out", str(tmp_path / "runs")]  # fmt: skip
    first = run(*args, "--workers", "2")
    assert first.returncode == 0, first.stderr
    folder = tmp_path / "runs" / "cut-in" / "per-hrl" / "seed0"
    config = json.loads((folder / "config.json").read_text())
    assert config["env_settings"]["density"] == "low" and config["env_settings"]["obstacle"]
    assert config["checkpoint_every"] == 1
    assert config["validation"]["every"] == 1 and config["validation"]["episodes"] == 1
    assert len((folder / "validation.csv").read_text().splitlines()) == 3  # header + 2
    assert (folder / "selection.json").exists() and not (folder / "eval_summary.json").exists()
    # an unfinished run without --resume: refused before any job starts, as a single run
    (folder / "selection.json").unlink()
    refused = run(*args, "--workers", "2")
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "--resume" in refused.stderr


def test_train_writes_tensorboard_curves(tmp_path):
    """--tensorboard DIR: one scalar per training episode and per validation, under the
    run's scenario/method/seed, readable by TensorBoard's own reader."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    r = run("train", "--method", "per-hrl", "--scenario", "cut-in", "--profile", "smoke",
            "--episodes", "3", "--validate-every", "1", "--validate-episodes", "1",
            "--no-evaluate", "--out", str(tmp_path / "runs"),
            "--tensorboard", str(tmp_path / "tb"))  # fmt: skip
    assert r.returncode == 0, r.stderr
    logs = tmp_path / "tb" / "cut-in" / "per-hrl" / "seed0"
    events = EventAccumulator(str(logs))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/success", "train/reward", "train/epsilon", "validation/success_rate"} <= tags
    assert [e.step for e in events.Scalars("train/reward")] == [1, 2, 3]
    import csv

    from rampbench.files import row_cell, same_cell

    with open(tmp_path / "runs" / "cut-in" / "per-hrl" / "seed0" / "train_episodes.csv") as fh:
        rows = [r["reward"] for r in csv.DictReader(fh)]  # the rows stay the record
    curve = [row_cell(e.value) for e in events.Scalars("train/reward")]  # float32, all digits
    assert len(curve) == len(rows) and all(map(same_cell, rows, curve)), (rows, curve)
    assert [e.step for e in events.Scalars("validation/success_rate")] == [1, 2, 3]


def test_conditions_list_as_json_and_evaluate_under_one():
    proc = run("list", "conditions", "--json")
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    assert {"name", "description", "critical"} <= set(rows[0])
    names = [r["name"] for r in rows]
    assert names[0] == "mixture" and "obstacle" in names
    assert sum(r["critical"] for r in rows) >= 3
    proc = run(
        *("evaluate", "--method", "constant", "--variant", "safe-then-danger"),
        *("--scenario", "cut-in", "--condition", "platoon", "--episodes", "2", "--json"),
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["condition"] == "platoon" and summary["variant"] == "safe-then-danger"
    proc = run("evaluate", "--method", "random", "--scenario", "cut-in", "--condition", "rush")
    assert proc.returncode == 2 and "condition" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_seeds_take_ranges_and_refuse_repeats():
    import typer

    from rampbench.cli.app import parse_seeds

    assert parse_seeds("0-2,5") == [0, 1, 2, 5] and parse_seeds("7") == [7]
    for bad in ("1,1", "0-2,2", "a-b", ""):
        with pytest.raises((SystemExit, typer.Exit)):
            parse_seeds(bad)
