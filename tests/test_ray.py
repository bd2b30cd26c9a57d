"""The Ray backend: a smoke grid on a local Ray gives the local backend's run folders."""

import csv

import pytest

from rampbench.backends import run_local, run_ray
from rampbench.jobs import ConditionJob, EvalJob, TrainJob, training_grid
from rampbench.resume_state import resume_folder
from rampbench.training import WALL_COLUMNS

ray = pytest.importorskip("ray")


@pytest.fixture(scope="session")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _rows(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in csv.DictReader(fh)]


def test_ray_smoke_grid_equals_local(local_ray, tmp_path):
    jobs = [
        *training_grid(["cut-out"], ["per-hrl"], [""], [1], "smoke"),
        EvalJob("cut-in", "random", "high", 2),
        TrainJob("cut-in", "no-such-method", "", 0, 1, 1, "smoke"),
    ]
    local = {r.job.label(): r for r in run_local(jobs[:2], tmp_path / "local", workers=1)}
    remote = {r.job.label(): r for r in run_ray(jobs, tmp_path / "ray", max_retries=1)}
    assert all(r.ok for r in local.values())
    assert remote["train cut-out per-hrl seed1"].ok and remote["evaluate cut-in random high"].ok
    failed = remote["train cut-in no-such-method seed0"]
    assert not failed.ok and "no-such-method" in failed.message  # reported, not dropped
    run = "runs/cut-out/per-hrl/seed1"
    for name in ("train_episodes.csv", "eval_episodes.csv"):
        assert _rows(tmp_path / "ray" / run / name) == _rows(tmp_path / "local" / run / name)
    assert (tmp_path / "ray" / run / "DONE").exists()
    # resume state neither comes back nor stays on the worker once the run is selected
    assert not resume_folder(tmp_path / "ray" / run).exists()
    ref = "reference/cut-in/random/high/eval_episodes.csv"
    assert _rows(tmp_path / "ray" / ref) == _rows(tmp_path / "local" / ref)
    # a condition job ships its finished run to the worker and brings back its evaluation
    condition = ConditionJob("cut-out", "per-hrl", "", 1, "low", 1)
    [result] = run_ray([condition], tmp_path / "ray", max_retries=0)
    assert result.ok, result.message
    assert (condition.folder(tmp_path / "ray") / "eval_episodes.csv").exists()
    assert not (tmp_path / "ray" / run / "checkpoint.pt").exists()
    assert not resume_folder(tmp_path / "ray" / run).exists()


def test_a_seed_batch_on_ray_brings_back_every_seeds_run(local_ray, tmp_path):
    """A seed batch is one Ray task: every seed's run folder comes back (none left on the
    worker), each equal to the local pool's."""
    from rampbench.jobs import seed_batches

    [batch] = seed_batches(training_grid(["cut-in"], ["per-hrl"], [""], [0, 1], "smoke"), 2)
    [local] = run_local([batch], tmp_path / "local", workers=1)
    [remote] = run_ray([batch], tmp_path / "ray", max_retries=0)
    assert local.ok and remote.ok, remote.message
    for member in batch.members:
        run = member.folder(tmp_path / "ray").relative_to(tmp_path / "ray")
        assert (tmp_path / "ray" / run / "DONE").exists()
        for name in ("train_episodes.csv", "eval_episodes.csv"):
            assert _rows(tmp_path / "ray" / run / name) == _rows(tmp_path / "local" / run / name)
