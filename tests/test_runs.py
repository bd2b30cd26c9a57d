"""One path for a run: train → select → evaluate → DONE, for every caller; an interrupted
evaluation restarts; committed runs re-evaluate elsewhere without being touched."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch
from conftest import TINY, checksums
from typer.testing import CliRunner

from rampbench.cli import app
from rampbench.config import EnvSettings
from rampbench.evaluation import EvaluationExistsError
from rampbench.resume_state import resume_folder
from rampbench.runs import complete_run, evaluate_run


def git_untracked(root) -> list[str]:
    """The files ``git status`` would offer to add under ``root`` (a repository made
    there on first use)."""
    if not (root / ".git").exists():
        subprocess.run(["git", "init", "-q", str(root)], check=True)
    listed = subprocess.run(["git", "-C", str(root), "ls-files", "--others", "--exclude-standard"],
                            check=True, capture_output=True, text=True)  # fmt: skip
    return listed.stdout.split()


def test_done_comes_after_the_evaluation(finished):
    assert (finished / "DONE").exists() and (finished / "eval_summary.json").exists()
    assert finished.joinpath("DONE").stat().st_mtime_ns >= (
        finished.joinpath("eval_summary.json").stat().st_mtime_ns
    )
    summary = json.loads((finished / "eval_summary.json").read_text())
    assert summary["run"] == "cut-in/per-hrl/seed1" and summary["episodes"] == 2


def test_an_interrupted_evaluation_restarts(tmp_path):
    """SIGKILL as soon as the evaluation writes: no DONE, and the next call evaluates
    from scratch (the defect: DONE was written before the evaluation)."""
    out = tmp_path / "cut-out" / "per-hrl" / "seed3"
    script = (
        "from pathlib import Path\n"
        "from rampbench.config import EnvSettings\n"
        "from rampbench.runs import complete_run\n"
        f"complete_run('per-hrl', EnvSettings(scenario='cut-out'), Path({str(out)!r}),"
        f" eval_episodes=6, seed=3, episodes=2, method_config={TINY!r}, resume=True)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 240
    partial = out / "eval_episodes.csv.tmp"
    while time.time() < deadline and proc.poll() is None:
        if partial.exists() and len(partial.read_text().splitlines()) >= 2:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "DONE").exists() and not (out / "eval_summary.json").exists()
    assert git_untracked(tmp_path) == []  # the unfinished run is hidden from git
    subprocess.run([sys.executable, "-c", script], check=True, timeout=300)
    assert (out / "DONE").exists()
    assert not (out / ".gitignore").exists()
    assert "cut-out/per-hrl/seed3/DONE" in git_untracked(tmp_path)
    rows = (out / "eval_episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 6
    assert not list(out.glob("*.tmp"))


def test_a_finished_run_is_never_evaluated_over(finished):
    with pytest.raises(EvaluationExistsError):
        evaluate_run(finished, 2)


def test_evaluate_run_elsewhere_under_another_condition_leaves_the_run_untouched(
    finished, tmp_path
):
    before = checksums(finished)
    out = tmp_path / "high"
    result = CliRunner().invoke(app, [
        "evaluate", "--run", str(finished), "--episodes", "2", "--seed", "77321",
        "--density", "high", "--obstacle", "--out", str(out), "--json",
    ])  # fmt: skip
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "eval_summary.json").read_text())
    assert summary["density"] == "high" and summary["run"] == "cut-in/per-hrl/seed1"
    assert summary["episodes"] == 2 and not (out / ".gitignore").exists()
    assert checksums(finished) == before
    again = CliRunner().invoke(app, ["evaluate", "--run", str(finished), "--episodes", "2"])
    assert again.exit_code == 2 and "--out" in again.output


def test_out_is_the_root_of_the_run_folders_on_the_grid_too(tmp_path):
    """The defect: with the job grid, --out X wrote to parent(X)/runs."""
    out = tmp_path / "mine"
    result = CliRunner().invoke(app, [
        "train", "--method", "per-hrl", "--scenario", "cut-in", "--profile", "smoke",
        "--episodes", "1", "--seeds", "4,5", "--workers", "2", "--out", str(out),
    ])  # fmt: skip
    assert result.exit_code == 0, result.output
    for seed in (4, 5):
        assert (out / "cut-in" / "per-hrl" / f"seed{seed}" / "DONE").exists()
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("method", ["per-hrl", "robust-hrl", "d3qn-ddpg", "hids-drl"])
def test_the_same_seed_gives_the_same_run(method, tmp_path):
    """Training and evaluation rows, twice from scratch with one seed: identical but for
    wall-time columns (one torch thread, deterministic kernels, seeded everything)."""
    from rampbench.training import WALL_COLUMNS

    config = TINY if method == "per-hrl" else {"learning_starts": 16, "batch_size": 8}

    def rows(path):
        lines = path.read_text().splitlines()
        header = lines[0].split(",")
        keep = [i for i, name in enumerate(header) if name not in WALL_COLUMNS]
        return [[line.split(",")[i] for i in keep] for line in lines]

    folders = []
    for copy in ("a", "b"):
        folder = tmp_path / copy / "cut-out" / method / "seed7"
        complete_run(method, EnvSettings(scenario="cut-out"), folder, eval_episodes=2, seed=7,
                     episodes=2, method_config=config)  # fmt: skip
        folders.append(folder)
    a, b = folders
    for name in ("train_episodes.csv", "eval_episodes.csv"):
        assert rows(a / name) == rows(b / name), name
    assert (a / "selection.json").read_text() == (b / "selection.json").read_text()


def test_a_full_disk_stops_training_cleanly_and_resume_finishes(tmp_path):
    """The file-size limit (RLIMIT_FSIZE) stands in for a full disk: the first checkpoint
    cannot be written; exit 2 with one line, nothing half-written in its place; with
    room again, --resume finishes the run."""
    out = tmp_path / "runs"
    args = [
        "train",
        "--method",
        "per-hrl",
        "--scenario",
        "cut-in",
        "--profile",
        "smoke",
        "--episodes",
        "3",
        "--checkpoint-every",
        "1",
        "--seeds",
        "2",
        "--out",
        str(out),
    ]
    config = json.dumps(TINY)
    code = (
        "import resource, sys\n"
        "from rampbench import cli\n"
        "from rampbench.config import PROFILES\n"
        f"PROFILES['smoke'].method_config.update({config})\n"
        "limit = int(sys.argv[1])\n"
        "if limit: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))\n"
        "sys.argv = ['rampbench', *sys.argv[2:]]\n"
        "cli.main()\n"
    )
    full = subprocess.run([sys.executable, "-c", code, str(1_000_000), *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert full.returncode == 2, full.stderr
    assert "Traceback" not in full.stderr and "cannot write" in full.stderr, full.stderr
    folder = out / "cut-in" / "per-hrl" / "seed2"
    assert not (folder / "DONE").exists()
    assert not list(folder.glob("*.tmp"))  # a partial write never takes a file's name
    checkpoint = resume_folder(folder) / "checkpoint.pt"
    if checkpoint.exists():  # an earlier, smaller one: intact
        torch.load(checkpoint, weights_only=False)
    room = subprocess.run([sys.executable, "-c", code, "0", *args, "--resume"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert room.returncode == 0, room.stderr
    assert (folder / "DONE").exists()
    rows = (folder / "train_episodes.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1", "2"]


def test_a_full_disk_during_an_evaluation_is_one_line_and_a_rerun_finishes(finished, tmp_path):
    out = tmp_path / "elsewhere"
    code = (
        "import resource, sys\n"
        "from rampbench import cli\n"
        "limit = int(sys.argv[1])\n"
        "if limit: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))\n"
        "sys.argv = ['rampbench', *sys.argv[2:]]\n"
        "cli.main()\n"
    )
    args = ["evaluate", "--run", str(finished), "--episodes", "2", "--out", str(out)]
    full = subprocess.run([sys.executable, "-c", code, "20000", *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert full.returncode == 2 and "Traceback" not in full.stderr, full.stderr
    assert "cannot" in full.stderr and not (out / "eval_summary.json").exists()
    room = subprocess.run([sys.executable, "-c", code, "0", *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert room.returncode == 0, room.stderr
    assert json.loads((out / "eval_summary.json").read_text())["episodes"] == 2


def test_killed_between_the_summary_and_done_the_run_completes(finished, tmp_path):
    run = tmp_path / "cut-in" / "per-hrl" / "seed1"
    shutil.copytree(finished, run)
    (run / "DONE").unlink()
    summary = (run / "eval_summary.json").read_bytes()
    assert complete_run("per-hrl", EnvSettings(scenario="cut-in"), run, eval_episodes=2,
                        seed=1, episodes=2, method_config=TINY) is None  # fmt: skip
    assert (run / "DONE").exists() and (run / "eval_summary.json").read_bytes() == summary


@pytest.mark.parametrize("part", ["traffic_version", "planner_version", "reward"])
@pytest.mark.parametrize("finished_first", [True, False])
def test_a_run_of_other_shared_parts_is_refused(finished, tmp_path, part, finished_first):
    """A folder trained on another traffic model, planner or eq. 7 is neither resumed
    (two versions in one run) nor passed as this code's finished run (the defects:
    `train --resume` answered "trained" for a traffic-1 run, and for a reward-v2 run
    when v3 was asked for); its files stay as they were."""
    from rampbench.training import TrainingError

    run = tmp_path / "cut-in" / "per-hrl" / "seed1"
    shutil.copytree(finished, run)
    if not finished_first:
        for name in ("DONE", "eval_summary.json", "eval_episodes.csv", "selection.json"):
            (run / name).unlink(missing_ok=True)
    config = json.loads((run / "config.json").read_text())
    if part == "reward":
        config["env_settings"]["reward"] = "v2"
    else:
        config["env_config"][part] = 1
    (run / "config.json").write_text(json.dumps(config))
    before = checksums(run)
    with pytest.raises(TrainingError, match="was trained on .* move the folder away"):
        complete_run("per-hrl", EnvSettings(scenario="cut-in"), run, eval_episodes=2,
                     seed=1, episodes=2, method_config=TINY, resume=True)  # fmt: skip
    assert checksums(run) == before
    result = CliRunner().invoke(app, ["train", "--method", "per-hrl", "--scenario", "cut-in",
                                      "--profile", "smoke", "--seeds", "1", "--resume",
                                      "--out", str(tmp_path)])  # fmt: skip
    assert result.exit_code == 2 and "move the folder away" in result.output
    assert checksums(run) == before


def test_a_variant_run_of_its_own_reward_is_not_refused(finished, tmp_path):
    """The reward-v2 variant's folder records v2, which is what that variant asks for."""
    from rampbench.training import TrainingError

    run = tmp_path / "cut-in" / "per-hrl+reward-v2" / "seed1"
    shutil.copytree(finished, run)
    config = json.loads((run / "config.json").read_text())
    config["env_settings"]["reward"] = "v2"
    (run / "config.json").write_text(json.dumps(config))
    assert complete_run("per-hrl", EnvSettings(scenario="cut-in"), run, eval_episodes=2,
                        seed=1, episodes=2, method_config=TINY, resume=True,
                        variant="reward-v2") is None  # fmt: skip
    with pytest.raises(TrainingError, match="reward v2, this code runs .* reward v3"):
        complete_run("per-hrl", EnvSettings(scenario="cut-in"), run, eval_episodes=2,
                     seed=1, episodes=2, method_config=TINY, resume=True)  # fmt: skip
