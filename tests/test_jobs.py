"""The job grid: runs, skips what is complete, survives a failing job."""

from pathlib import Path

import pytest

from rampbench.backends import run_local
from rampbench.jobs import EvalJob, TrainJob, training_grid


def test_grid_runs_skips_and_reports_failures(tmp_path):
    jobs = [
        *training_grid(["cut-in"], ["per-hrl"], [""], [0], "smoke"),
        EvalJob("cut-out", "rule-based", "low", 2),
        TrainJob("cut-in", "no-such-method", "", 0, 1, 1, "smoke"),
    ]
    results = run_local(jobs, tmp_path, workers=2)
    by_label = {r.job.label(): r for r in results}
    assert by_label["train cut-in per-hrl seed0"].ok
    assert by_label["evaluate cut-out rule-based low"].ok
    failed = by_label["train cut-in no-such-method seed0"]
    assert not failed.ok and "no-such-method" in failed.message
    run = tmp_path / "runs" / "cut-in" / "per-hrl" / "seed0"
    assert (run / "DONE").exists() and (run / "eval_summary.json").exists()
    assert (
        tmp_path / "reference" / "cut-out" / "rule-based" / "low" / "eval_summary.json"
    ).exists()
    again = run_local(jobs[:2], tmp_path, workers=1)
    assert all(r.skipped for r in again)


def test_condition_jobs_evaluate_finished_runs_and_feed_the_report(tmp_path):
    import json

    from rampbench.jobs import REFERENCE_CONDITIONS, ConditionJob, reproduce_grid
    from rampbench.report import condition_rows, load_evaluations, load_runs

    early = ConditionJob("cut-in", "per-hrl", "", 0, "obstacle", 1)
    assert not run_local([early], tmp_path, workers=1)[0].ok  # no finished run yet
    run_local(training_grid(["cut-in"], ["per-hrl"], [""], [0], "smoke"), tmp_path, workers=1)
    result = run_local([early], tmp_path, workers=1)[0]
    assert result.ok, result.message
    summary = json.loads((early.folder(tmp_path) / "eval_summary.json").read_text())
    assert summary["condition"] == "obstacle" and summary["episodes"] == 1
    assert (early.run_folder(tmp_path) / "traces").is_dir()  # PER-HRL cut-in: Fig. 5's
    # a condition keeps its rows and summary; traces are the run's own evaluation's
    assert sorted(p.name for p in early.folder(tmp_path).iterdir()) == [
        "eval_episodes.csv", "eval_summary.json"]  # fmt: skip
    rows = condition_rows(load_runs(tmp_path / "runs"), load_evaluations(tmp_path))
    assert {(r["condition"], r["method"]) for r in rows} == {
        ("mixture", "per-hrl"), ("obstacle", "per-hrl")}  # fmt: skip
    # the reproduce grid evaluates every trained run under each named condition
    grid = reproduce_grid("quick")
    trained = [j for j in grid if isinstance(j, TrainJob)]
    named = len(REFERENCE_CONDITIONS) - 1  # every named condition but the mixture
    assert sum(isinstance(j, ConditionJob) for j in grid) == named * len(trained)


def test_a_condition_job_waits_for_its_run_and_then_goes_first(tmp_path):
    """Listed before its run, a condition job starts once the run has finished, and
    before the next training job: a grid stopped part-way leaves its finished runs
    whole."""
    from rampbench.backends import Schedule
    from rampbench.jobs import ConditionJob

    first, second = training_grid(["cut-in"], ["per-hrl"], [""], [0, 1], "smoke")
    condition = ConditionJob("cut-in", "per-hrl", "", 0, "obstacle", 1)
    order = Schedule([condition, first, second], tmp_path)
    assert order.next() == first  # the condition waits: its run is in the grid
    assert order.next() == second and order.next() is None
    order.ended(first)
    assert order.next() == condition
    started = []
    results = run_local([condition, first, second], tmp_path, workers=1,
                        on_result=lambda r: started.append(r.job))  # fmt: skip
    assert all(r.ok for r in results), [r.message for r in results]
    assert started == [first, condition, second]


def test_a_profile_overrides_every_method_config_of_its_runs(tmp_path, monkeypatch):
    """quick starts learning after a batch, so that its short runs exercise learning."""
    import json

    from rampbench.config import PROFILES, Profile

    short = Profile(name="smoke", train_episodes=2, eval_episodes=1, seeds=(0,),
                    description="test", method_config={"learning_starts": 64})  # fmt: skip
    monkeypatch.setitem(PROFILES, "smoke", short)
    assert PROFILES["quick"].method_config == {"learning_starts": 64}
    grid = training_grid(["cut-in"], ["per-hrl"], [""], [0], "smoke")
    [result] = run_local(grid, tmp_path, workers=1)  # in this process: the patched profile
    assert result.ok, result.message
    run = tmp_path / "runs" / "cut-in" / "per-hrl" / "seed0"
    config = json.loads((run / "config.json").read_text())
    assert config["method_config"]["learning_starts"] == 64
    episodes = (run / "train_episodes.csv").read_text().splitlines()
    assert float(episodes[-1].split(",")[episodes[0].split(",").index("updates")]) > 0


def test_evaluations_keep_only_the_traces_the_report_draws():
    from rampbench.runs import FIGURE_TRACES, kept_traces

    assert kept_traces("cut-in", "per-hrl") == FIGURE_TRACES
    assert kept_traces("cut-in", "rule-based", condition="medium") == FIGURE_TRACES
    for args in (("cut-out", "per-hrl"), ("cut-in", "per-hrl", "no-gat"),
                 ("cut-in", "robust-hrl"), ("cut-out", "rule-based")):  # fmt: skip
        assert kept_traces(*args) == 0
    assert kept_traces("cut-in", "rule-based", condition="obstacle") == 0


def test_seed_batches_group_the_seeds_of_each_configuration():
    from rampbench.jobs import SeedBatchJob, seed_batches

    jobs = [*training_grid(["cut-in"], ["per-hrl"], ["", "no-gat"], [0, 1, 2], "smoke"),
            EvalJob("cut-in", "random", "mixture", 3)]  # fmt: skip
    assert seed_batches(jobs, 1) == jobs
    batched = seed_batches(jobs, 2)
    kinds = [type(j).__name__ for j in batched]
    assert kinds == ["SeedBatchJob", "TrainJob", "SeedBatchJob", "TrainJob", "EvalJob"]
    first = batched[0]
    assert isinstance(first, SeedBatchJob)
    assert [j.seed for j in first.members] == [0, 1] and first.members[0].variant == ""
    assert batched[1].seed == 2 and batched[3].variant == "no-gat"
    assert first.label() == "train cut-in per-hrl seeds 0,1"


def test_a_method_can_keep_its_own_seed_batch_size():
    """The paper profile trains Robust-HRL one seed at a time (batching saves it nothing,
    and a single seed fits the end of a working session) and the other learners in
    fives."""
    from rampbench.config import PROFILES
    from rampbench.jobs import SeedBatchJob, seed_batches

    jobs = training_grid(["cut-in"], ["per-hrl", "robust-hrl"], [""], [0, 1, 2], "smoke")
    batched = seed_batches(jobs, 3, {"robust-hrl": 1})
    assert [j.label() for j in batched] == [
        "train cut-in per-hrl seeds 0,1,2", "train cut-in robust-hrl seed0",
        "train cut-in robust-hrl seed1", "train cut-in robust-hrl seed2",
    ]  # fmt: skip
    assert isinstance(batched[0], SeedBatchJob)
    assert seed_batches(jobs, 3, {"robust-hrl": 2})[1:] == [SeedBatchJob(tuple(jobs[3:5])), jobs[5]]
    paper = PROFILES["paper"]
    assert paper.seed_batch_of("robust-hrl") == 1
    assert paper.seed_batch_of("per-hrl") == paper.seed_batch_of("hids-drl") == 5


def test_a_part_of_the_grid_is_its_runs_with_their_batches_and_conditions():
    """``reproduce --only/--seeds``: the named runs' training jobs and condition
    evaluations, a seed batch whole when it makes a named seed (a run depends on its
    batch), the references only when named."""
    from rampbench.config import PROFILES
    from rampbench.jobs import (
        ConditionJob,
        SeedBatchJob,
        reproduce_grid,
        seed_batches,
        select_jobs,
    )

    grid = seed_batches(reproduce_grid("paper"), *PROFILES["paper"].seed_batch_sizes())
    assert select_jobs(grid) == grid
    robust = select_jobs(grid, ["robust-hrl"], [2])
    assert [j.label() for j in robust if isinstance(j, TrainJob)] == [
        "train cut-in robust-hrl seed2", "train cut-out robust-hrl seed2"]  # fmt: skip
    assert len(robust) == 2 + 2 * 9 and all(
        j.seed == 2 and j.method == "robust-hrl" for j in robust[2:])  # fmt: skip
    no_gat = select_jobs(grid, ["per-hrl+no-gat"], [3])
    batches = [j for j in no_gat if isinstance(j, SeedBatchJob)]
    assert [j.label() for j in batches] == [
        "train cut-in per-hrl+no-gat seeds 0,1,2,3,4",
        "train cut-out per-hrl+no-gat seeds 0,1,2,3,4",
    ]
    conditions = [j for j in no_gat if isinstance(j, ConditionJob)]
    assert len(conditions) == 2 * 5 * 9 and {j.variant for j in conditions} == {"no-gat"}
    assert len(no_gat) == len(batches) + len(conditions)
    references = select_jobs(grid, ["references"])
    assert references and all(isinstance(j, EvalJob) for j in references)
    assert references == [j for j in grid if isinstance(j, EvalJob)]
    seven = select_jobs(grid, seeds=[7])  # every configuration's seed 7, batches whole
    assert not any(isinstance(j, EvalJob) for j in seven)
    assert {j.label() for j in seven if isinstance(j, SeedBatchJob)} >= {
        "train cut-in per-hrl seeds 5,6,7,8,9"}  # fmt: skip
    assert {j.seed for j in seven if isinstance(j, TrainJob)} == {7}  # Robust-HRL's singles
    assert {j.seed for j in seven if isinstance(j, ConditionJob)} == {5, 6, 7, 8, 9}


def test_a_seed_batch_job_trains_its_seeds_together_and_completes(tmp_path):
    from rampbench.jobs import seed_batches

    jobs = seed_batches(training_grid(["cut-in"], ["per-hrl"], [""], [0, 1], "smoke"), 2)
    (result,) = run_local(jobs, tmp_path, workers=1)
    assert result.ok, result.message
    for seed in (0, 1):
        assert (tmp_path / "runs" / "cut-in" / "per-hrl" / f"seed{seed}" / "DONE").exists()
    assert jobs[0].complete(tmp_path)


def test_a_pool_worker_ends_with_the_process_that_started_it(tmp_path):
    """A worker whose parent is killed must not go on writing its job's run folders
    (a resumed grid would train them too): it gets SIGTERM when its parent ends."""
    import os
    import subprocess
    import sys
    import time

    if sys.platform != "linux":
        pytest.skip("the parent-death signal is Linux's")
    code = (
        "import multiprocessing as mp, os, time\n"
        "from rampbench.backends import die_with_parent\n"
        "def child(parent):\n"
        "    die_with_parent(parent)\n"
        "    time.sleep(60)\n"
        "if __name__ == '__main__':\n"
        "    p = mp.get_context('fork').Process(target=child, args=(os.getpid(),))\n"
        "    p.start()\n"
        "    time.sleep(1.0)\n"  # the child has armed its signal
        "    print(p.pid, flush=True)\n"
        "    os._exit(0)\n"
    )
    parent = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60, check=True)  # fmt: skip
    worker = int(parent.stdout.split()[0])

    def alive() -> bool:
        try:
            state = Path(f"/proc/{worker}/status").read_text()
        except FileNotFoundError:
            return False
        return "\nState:\tZ" not in state  # a zombie has ended

    deadline = time.monotonic() + 10
    while alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    running = alive()
    if running:
        os.kill(worker, 9)
    assert not running


def test_grid_progress_counts_trained_and_whole_runs_and_lists_them(tmp_path, monkeypatch, capsys):
    """A run is whole once trained and evaluated under every named condition; `status
    --finished` lists whole runs and finished references, one folder a line."""
    import rampbench.jobs
    from rampbench.cli import status
    from rampbench.jobs import ConditionJob, grid_progress

    trained = training_grid(["cut-in"], ["per-hrl"], [""], [0, 1, 2], "quick")
    conditions = [ConditionJob("cut-in", "per-hrl", "", j.seed, c, 3)
                  for j in trained for c in ("low", "high")]  # fmt: skip
    reference = EvalJob("cut-in", "rule-based", "low", 3)
    grid = [reference, *trained, *conditions]
    for job in trained[:2]:  # seeds 0 and 1 trained; only seed 0 evaluated under both
        for name in ("DONE", "eval_summary.json"):
            (job.folder(tmp_path) / name).parent.mkdir(parents=True, exist_ok=True)
            (job.folder(tmp_path) / name).write_text("{}")
    for job in [*conditions[:2], conditions[2]]:
        job.folder(tmp_path).mkdir(parents=True)
        (job.folder(tmp_path) / "eval_summary.json").write_text("{}")
    unfinished = trained[2].folder(tmp_path)
    unfinished.mkdir(parents=True)
    (unfinished / "train_episodes.csv").write_text("episode,success\n1,0\n2,1\n")
    [row], references, reference_jobs = grid_progress(grid, tmp_path)
    assert (row.name, row.seeds, row.trained, row.whole) == ("per-hrl", 3, 2, 1)
    assert (row.conditions, row.condition_jobs, row.episodes) == (3, 6, 2)
    assert row.whole_folders == (trained[0].folder(tmp_path),)
    assert (references, reference_jobs) == ([], 1)
    monkeypatch.setattr(rampbench.jobs, "reproduce_grid", lambda profile: grid)
    status(profile="quick", root=tmp_path, finished=True)
    assert capsys.readouterr().out.split() == [trained[0].folder(tmp_path).as_posix()]
    status(profile="quick", root=tmp_path, finished=False)
    assert "runs trained 2 of 3, whole 1 of 3; condition evaluations 3 of 6" in " ".join(
        capsys.readouterr().out.split()
    )
