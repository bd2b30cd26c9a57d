"""Wall time of ``make reproduce`` for a profile, estimated from timed runs.

Reads the finished run and reference folders under the given results roots and, for
every job of the target profile's grid, takes

* its measured wall time, if that job (same scenario, method, variant, profile) is
  among the finished runs;
* otherwise the same configuration's measured seconds per training episode (episodes
  with learning under way, i.e. after ``learning_starts``) times the target's training
  episodes, plus its seconds per greedy episode (evaluation) times the target's
  evaluation and validation episodes.

Jobs are then packed onto ``--workers`` workers longest first (the local pool takes the
next job when a worker frees up) and the makespan reported. Times were measured on the
machine that ran them, under whatever else shared its cores.

With ``--bare-episodes N`` it also measures bare stepping (random policy, N episodes per
scenario, nothing else) and reports the floor no learning speed-up can go below: every
decision of the grid's episodes (training, validation, evaluation; decisions per
episode as measured in the timed runs) simulated at that rate, on perfectly scaling
workers.

    python benchmarks/estimate_reproduce.py --profile paper results/quick results/paper \
        results/paper-time-limit-truncated [--bare-episodes 6]
"""

from __future__ import annotations

import argparse
import heapq
import json
import statistics
from pathlib import Path

from _common import emit  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.config import PROFILES
from rampbench.jobs import ConditionJob, EvalJob, reproduce_grid
from rampbench.report import load_evaluations, load_runs


def _per_episode(roots: list[Path]):
    """(scenario, label) -> training s/episode, greedy s/episode, measured jobs."""
    train: dict[tuple, list[float]] = {}
    greedy: dict[tuple, list[float]] = {}
    measured: dict[tuple, float] = {}
    for root in roots:
        for run in load_runs(root / "runs"):
            if not run.done or not (run.path / "eval_summary.json").exists():
                continue
            key = (run.scenario, run.label)
            learning = [float(r["episode_time_s"]) for r in run.train if float(r["updates"]) > 0]
            if learning:  # runs too short to start learning say nothing about its cost
                train.setdefault(key, []).append(statistics.mean(learning))
                train.setdefault((run.scenario, "*"), []).append(statistics.mean(learning))
            summary = json.loads((run.path / "eval_summary.json").read_text(encoding="utf-8"))
            if summary.get("wall_time_s") and run.eval:
                greedy.setdefault(key, []).append(summary["wall_time_s"] / len(run.eval))
                total = float(run.train[-1]["wall_time_s"]) + summary["wall_time_s"]
                measured[(*key, run.config.get("profile"), run.seed)] = total
            else:  # evaluations without a wall time: the acting-only training episodes
                acting = [float(r["episode_time_s"]) for r in run.train
                          if float(r["updates"]) == 0]  # fmt: skip
                if acting:
                    greedy.setdefault(key, []).append(statistics.mean(acting))
                    greedy.setdefault((run.scenario, "*"), []).append(statistics.mean(acting))
        for ev in load_evaluations(root / "reference"):
            if ev.settings.get("wall_time_s"):
                key = (ev.settings["scenario"], ev.settings["method"], ev.condition)
                greedy.setdefault(key, []).append(ev.settings["wall_time_s"] / len(ev.rows))
    return train, greedy, measured


def greedy_episodes(job, profile) -> int:
    """A training job's greedy episodes: its evaluation and its validations."""
    validations = -(-job.episodes // profile.validate_every) if profile.validate_every else 0
    return job.eval_episodes + validations * profile.validate_episodes


def estimate(profile: str, roots: list[Path], workers: int) -> tuple[float, list[str]]:
    train, greedy, measured = _per_episode(roots)
    p = PROFILES[profile]
    seconds, notes = [], []
    for job in reproduce_grid(profile):
        if isinstance(job, EvalJob):
            key = (job.scenario, job.method, job.condition)
            per = (greedy.get(key) or greedy.get((job.scenario, job.method, "medium"))
                   or greedy.get((job.scenario, "*")))  # fmt: skip
            if not per:
                notes.append(f"no timing for {job.label()}")
                continue
            seconds.append(statistics.median(per) * job.episodes)
            continue
        label = f"{job.method}+{job.variant}" if job.variant else job.method
        if isinstance(job, ConditionJob):
            per = greedy.get((job.scenario, label)) or greedy.get((job.scenario, "*"))
            if not per:
                notes.append(f"no timing for {job.label()}")
                continue
            seconds.append(statistics.median(per) * job.episodes)
            continue
        done = measured.get((job.scenario, label, profile, job.seed))
        if done is not None:
            seconds.append(done)
            continue
        key = (job.scenario, label)
        if key not in greedy:
            notes.append(f"no timing for {job.label()}")
            continue
        if key not in train:
            if (job.scenario, "*") not in train:
                notes.append(f"no timing for {job.label()}")
                continue
            note = f"{label} on {job.scenario}: no learning episode timed; the scenario's median"
            if note not in notes:
                notes.append(note)
            key_train = (job.scenario, "*")
        else:
            key_train = key
        seconds.append(statistics.median(train[key_train]) * job.episodes
                       + statistics.median(greedy[key]) * greedy_episodes(job, p))  # fmt: skip
    finish = [0.0] * workers
    heapq.heapify(finish)
    for s in sorted(seconds, reverse=True):
        heapq.heappush(finish, heapq.heappop(finish) + s)
    return max(finish), notes + [f"{len(seconds)} jobs, {sum(seconds) / 3600:.1f} CPU-hours"]


def decisions_per_episode(roots: list[Path]) -> dict[str, float]:
    """Scenario -> median decisions per episode over the timed runs' episodes."""
    counts: dict[str, list[int]] = {}
    for root in roots:
        for run in load_runs(root / "runs"):
            rows = [*run.train, *run.eval]
            counts.setdefault(run.scenario, []).extend(int(float(r["decisions"])) for r in rows)
    return {k: statistics.median(v) for k, v in counts.items() if v}


def simulation_floor(profile: str, roots: list[Path], workers: int, episodes: int) -> list[str]:
    """The grid's decisions at bare-stepping speed: what remains if learning were free."""
    from training_speed import bare  # benchmarks run as scripts

    per_episode = decisions_per_episode(roots)
    p = PROFILES[profile]
    rate = {scenario: bare(scenario, episodes, seed=0) for scenario in per_episode}
    seconds = 0.0
    for job in reproduce_grid(profile):
        if job.scenario not in rate:
            continue
        n = job.episodes
        if not isinstance(job, (EvalJob, ConditionJob)):
            n += greedy_episodes(job, p)
        seconds += n * per_episode[job.scenario] / rate[job.scenario]
    rates = ", ".join(f"{k} {1000 / v:.1f} ms" for k, v in sorted(rate.items()))
    return [
        f"simulation alone (every decision of the grid at bare-stepping speed — {rates} per"
        f" decision, {', '.join(f'{k} {v:.0f}' for k, v in sorted(per_episode.items()))}"
        f" decisions per episode — no learning, {workers} perfectly scaling workers):"
        f" **{seconds / 3600 / workers:.1f} h**"
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("roots", nargs="+", type=Path, help="results roots with timed runs")
    parser.add_argument("--profile", default="paper")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--bare-episodes",
        type=int,
        default=0,
        help="measure bare stepping over N episodes per scenario for the floor",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    wall, notes = estimate(args.profile, args.roots, args.workers)
    if args.bare_episodes:
        notes += simulation_floor(args.profile, args.roots, args.workers, args.bare_episodes)
    lines = [
        f"## Estimated `make reproduce PROFILE={args.profile}`"
        " (`benchmarks/estimate_reproduce.py`)",
        "",
        f"from the timed runs under {', '.join(f'`{r.as_posix()}`' for r in args.roots)};"
        f" {args.workers} workers, longest job first",
        "",
        f"- estimated wall time: **{wall / 3600:.1f} h**",
        *[f"- {n}" for n in notes],
    ]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
