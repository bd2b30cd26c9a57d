"""The job grid: runs, skips what is complete, survives a failing job."""

from rampbench.jobs import EvalJob, TrainJob, run_local, training_grid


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
