"""Wall time of ``make reproduce`` for a profile, estimated from timed runs.

Reads the finished run and reference folders under the given results roots and, for
every job of the target profile's grid, takes

* its measured wall time, if that job (same scenario, method, variant, profile) is
  among the finished runs;
* otherwise the same configuration's measured seconds per training decision (in episodes
  with learning under way, i.e. after ``learning_starts``) and per greedy decision
  (evaluation, validation), times the target's episodes and the scenario's decisions per
  episode (median over the timed runs' episodes). Decisions, not episodes, because
  episode lengths differ between the early episodes that short runs time and a long
  run's: the same learning cost per episode would price the paper profile by the quick
  profile's short, mostly random episodes.

Training is priced per seed batch (``--seed-batch``, the profile's per method by default,
as ``make reproduce`` trains): a run's ``config.json`` names the batch it trained in
(``seed_batch``), and its episode times are the batch's wall time, every seed of the
batch stepping in each tick, so a batched run's seconds per decision over the batch size
is a seed's share. A batch job costs its seeds' shares (measured: its slowest seed's
training wall time, its evaluations in turn); a configuration timed only at another batch
size is priced from that size, and the notes say so.

Jobs are then packed onto ``--workers`` workers longest first (the local pool takes the
next job when a worker frees up) and the makespan reported. Times were measured on the
machine that ran them, under whatever else shared its cores: the machine can change
between sessions, so ``--timed-at`` prices every job from the runs and evaluations made
at the given commits alone (those of one session on one machine), and names what it had
to price from other timings.

With ``--bare-episodes N`` it also measures bare stepping (random policy, N episodes per
scenario, nothing else) and reports the floor no learning speed-up can go below: every
decision of the grid's episodes (training, validation, evaluation; decisions per
episode as measured in the timed runs) simulated at that rate, on perfectly scaling
workers; and the floor with each learned configuration's greedy decisions (N greedy
episodes of freshly initialised weights) priced at their own cost.

    python benchmarks/estimate_reproduce.py --profile paper results/quick results/paper \
        results/paper-time-limit-truncated [--bare-episodes 6] [--timed-at a8fbc1f]
"""

from __future__ import annotations

import argparse
import heapq
import json
import statistics
import time
from pathlib import Path

from _common import emit  # benchmarks run as scripts: python benchmarks/NAME.py

from rampbench.config import PROFILES
from rampbench.jobs import ConditionJob, EvalJob, SeedBatchJob, reproduce_grid, seed_batches
from rampbench.report import load_evaluations, load_runs
from rampbench.report.folders import training_seconds


def _per_decision(rows: list[dict], seconds: float | None = None) -> float | None:
    """Seconds per decision of episode rows (their own episode times, or ``seconds``)."""
    decisions = sum(float(r["decisions"]) for r in rows)
    if not rows or decisions <= 0:
        return None
    total = sum(float(r["episode_time_s"]) for r in rows) if seconds is None else seconds
    return total / decisions


def _at(commit: object, commits: tuple[str, ...] | None) -> bool:
    """Whether a recorded commit is among ``commits`` (prefixes; None: every commit)."""
    return commits is None or any(str(commit).startswith(c) for c in commits)


def batch_size(config: dict) -> int:
    """How many seeds a run trained with (itself included)."""
    return len(config.get("seed_batch") or [config.get("seed")])


def _per_decision_costs(roots: list[Path], commits: tuple[str, ...] | None = None):
    """(scenario, label) and (scenario, label, batch size) -> training s/decision per seed,
    (scenario, label) -> greedy s/decision; measured jobs. Only runs trained and
    evaluations made at ``commits`` (None: all)."""
    train: dict[tuple, list[float]] = {}
    greedy: dict[tuple, list[float]] = {}
    measured: dict[tuple, float] = {}

    def add(table: dict, key: tuple, value: float | None, pooled: bool = True) -> None:
        if value is not None:
            table.setdefault(key, []).append(value)
            if pooled:
                table.setdefault((key[0], "*"), []).append(value)

    for root in roots:
        for run in load_runs(root / "runs"):
            if not run.done or not (run.path / "eval_summary.json").exists():
                continue
            if not _at(run.config.get("git_commit"), commits):
                continue
            key = (run.scenario, run.label)
            size = batch_size(run.config)
            # runs too short to start learning say nothing about its cost; a batched
            # run's episode times are its batch's: a seed's share is 1 / size of them
            learning = _per_decision([r for r in run.train if float(r["updates"]) > 0])
            share = None if learning is None else learning / size
            add(train, (*key, size), share, pooled=False)
            add(train, key, share)
            summary = json.loads((run.path / "eval_summary.json").read_text(encoding="utf-8"))
            if summary.get("wall_time_s") and run.eval:
                add(greedy, key, _per_decision(run.eval, summary["wall_time_s"]), pooled=False)
                measured[(*key, run.config.get("profile"), run.seed)] = (
                    training_seconds(run.train),
                    summary["wall_time_s"],
                    size,
                )
            else:  # evaluations without a wall time: the acting-only training episodes
                acting = [r for r in run.train if float(r["updates"]) == 0]
                add(greedy, key, _per_decision(acting))
        for ev in load_evaluations(root / "reference"):
            if ev.settings.get("wall_time_s") and _at(ev.settings.get("git_commit"), commits):
                key = (ev.settings["scenario"], ev.settings["method"], ev.condition)
                add(greedy, key, _per_decision(ev.rows, ev.settings["wall_time_s"]), False)
    return train, greedy, measured


def greedy_episodes(job, profile) -> int:
    """A training job's greedy episodes: its evaluation and its validations."""
    validations = -(-job.episodes // profile.validate_every) if profile.validate_every else 0
    return job.eval_episodes + validations * profile.validate_episodes


def _configuration(job) -> str:
    """A grid job's method, with its ablation: ``per-hrl+no-gat``."""
    variant = getattr(job, "variant", "")
    return f"{job.method}+{variant}" if variant else job.method


def _price(job, costs, n: float, p, notes: list[str], strict: bool = False) -> float | None:
    """Seconds of one grid job from per-decision ``costs``; None without a timing.
    ``n``: the scenario's decisions per episode. ``strict``: from the job's own method
    or configuration only (no ablation priced as its full method, no scenario median).
    A seed batch: its seeds' shares, or its measured wall time when every seed of it
    was timed in a batch of its size."""
    train, greedy, measured = costs
    if isinstance(job, SeedBatchJob):
        size = len(job.members)
        found = [measured.get((m.scenario, _configuration(m), p.name, m.seed)) for m in job.members]
        if all(f is not None and f[2] == size for f in found):
            return max(f[0] for f in found) + sum(f[1] for f in found)  # type: ignore[index]
        prices = [_price_seed(m, costs, n, p, notes, strict, size) for m in job.members]
        return None if any(x is None for x in prices) else sum(prices)  # type: ignore[misc]
    if isinstance(job, EvalJob):
        per = (greedy.get((job.scenario, job.method, job.condition))
               or greedy.get((job.scenario, job.method, "medium"))
               or (None if strict else greedy.get((job.scenario, "*"))))  # fmt: skip
        return statistics.median(per) * job.episodes * n if per else None
    label = _configuration(job)
    if isinstance(job, ConditionJob):
        # an untimed ablation's evaluations priced as its full method's, as its training
        per = greedy.get((job.scenario, label)) or (
            None if strict else greedy.get((job.scenario, job.method))
        )
        return statistics.median(per) * job.episodes * n if per else None
    done = measured.get((job.scenario, label, p.name, job.seed))
    if done is not None and done[2] == 1:
        return done[0] + done[1]
    return _price_seed(job, costs, n, p, notes, strict, 1)


def _price_seed(job, costs, n: float, p, notes: list[str], strict: bool, size: int) -> float | None:
    """Seconds of one seed's training and greedy episodes in a batch of ``size``."""
    train, greedy, _ = costs
    label = _configuration(job)
    key = (job.scenario, label)
    if not strict and key not in greedy and job.variant and (job.scenario, job.method) in greedy:
        # an untimed ablation priced as its full method (each removes a part: at most
        # the full method's cost)
        note = f"{label} on {job.scenario}: not timed; priced as {job.method}"
        if note not in notes:
            notes.append(note)
        key = (job.scenario, job.method)
    if key not in greedy:
        return None
    key_train: tuple = (*key, size)
    if key_train not in train and key in train:
        sizes = sorted({k[2] for k in train if len(k) == 3 and k[:2] == key})
        note = (f"{label} on {job.scenario}: not timed in batches of {size}; priced from "
                f"batches of {', '.join(map(str, sizes))}")  # fmt: skip
        if note not in notes:
            notes.append(note)
        key_train = key
    if key_train not in train:
        if strict or (job.scenario, "*") not in train:
            return None
        note = f"{label} on {job.scenario}: no learning episode timed; the scenario's median"
        if note not in notes:
            notes.append(note)
        key_train = (job.scenario, "*")
    learning = statistics.median(train[key_train]) * job.episodes
    acting = statistics.median(greedy[key]) * greedy_episodes(job, p)
    return n * (learning + acting)


def price_grid(
    profile: str,
    roots: list[Path],
    commits: tuple[str, ...] | None = None,
    seed_batch: int | None = None,
) -> tuple[list[tuple], list[str], dict]:
    """(job, seconds) of every job of the profile's grid that has a timing, notes, and
    the training s/decision it priced from (``seed_batch``: every method's batch size;
    None: the profile's, per method, as ``make reproduce`` trains).
    With ``commits``, jobs are priced from the
    runs and evaluations made at those commits (one machine's, say); a job they leave
    untimed is priced from every timed run, and the notes say how many."""
    selected = _per_decision_costs(roots, commits)
    everything = _per_decision_costs(roots) if commits else selected
    per_episode = decisions_per_episode(roots)
    p = PROFILES[profile]
    priced: list[tuple] = []
    notes: list[str] = []
    outside: list[float] = []  # seconds of the jobs priced outside ``commits``
    for job in seed_batches(reproduce_grid(profile), *p.seed_batch_sizes(seed_batch)):
        scenario = job.members[0].scenario if isinstance(job, SeedBatchJob) else job.scenario
        s = None
        if scenario in per_episode:
            # at ``commits``, only the job's own configuration: a cross-configuration
            # guess there would hide that the job was never timed on that machine
            s = _price(job, selected, per_episode[scenario], p, notes, strict=bool(commits))
            if s is None and everything is not selected:
                s = _price(job, everything, per_episode[scenario], p, notes)
                if s is not None:
                    outside.append(s)
        if s is None:
            notes.append(f"no timing for {job.label()}")
            continue
        priced.append((job, s))
    if commits:
        notes.append(
            f"priced from the runs and evaluations at {', '.join(commits)}; "
            + (f"{len(outside)} jobs ({sum(outside) / 3600:.2f} CPU-hours) untimed there,"
               " priced from the timings at other commits" if outside
               else "every priced job timed there")
        )  # fmt: skip
    return priced, notes, selected[0]


def estimate(
    profile: str,
    roots: list[Path],
    workers: int,
    commits: tuple[str, ...] | None = None,
    seed_batch: int | None = None,
) -> tuple[float, list[str]]:
    """Makespan of the profile's grid on ``workers`` (longest job first), and notes."""
    priced, notes, _ = price_grid(profile, roots, commits, seed_batch)
    return makespan(priced, workers, notes)


def makespan(priced: list[tuple], workers: int, notes: list[str]) -> tuple[float, list[str]]:
    """The wall time of priced jobs on ``workers``, longest first, and notes."""
    seconds = [s for _, s in priced]
    longest = max(((s, job.label()) for job, s in priced), default=(0.0, ""))
    finish = [0.0] * workers
    heapq.heapify(finish)
    for s in sorted(seconds, reverse=True):
        heapq.heappush(finish, heapq.heappop(finish) + s)
    critical = (f"critical path on a Ray cluster with a worker per job: the longest job,"
                f" {longest[1]}, **{longest[0] / 3600:.2f} h**")  # fmt: skip
    return max(finish), notes + [f"{len(seconds)} jobs, {sum(seconds) / 3600:.1f} CPU-hours",
                                 critical]  # fmt: skip


def cost_table(priced: list[tuple], train: dict) -> list[str]:
    """Where the grid's CPU time goes: per configuration, its training cost per decision
    in the timed runs (learning episodes, ``train``) and its share of the grid."""
    hours: dict[str, float] = {}
    for job, s in priced:
        name = _configuration(job.members[0] if isinstance(job, SeedBatchJob) else job)
        hours[name] = hours.get(name, 0.0) + s / 3600
    total = sum(hours.values()) or 1.0
    lines = [
        "| configuration | training ms / decision, cut-in (runs) | cut-out (runs) |"
        " CPU-hours in the grid | share |",
        "|---|---|---|---|---|",
    ]
    for name, h in sorted(hours.items(), key=lambda kv: -kv[1]):
        cells = []
        for scenario in ("cut-in", "cut-out"):
            per = train.get((scenario, name))
            cells.append(f"{1e3 * statistics.median(per):.1f} ({len(per)})" if per else "—")
        lines.append(f"| {name} | {cells[0]} | {cells[1]} | {h:.2f} | {100 * h / total:.0f} % |")
    return lines


def decisions_per_episode(roots: list[Path]) -> dict[str, float]:
    """Scenario -> median decisions per episode over the timed runs' episodes."""
    counts: dict[str, list[int]] = {}
    for root in roots:
        for run in load_runs(root / "runs"):
            rows = [*run.train, *run.eval]
            counts.setdefault(run.scenario, []).extend(int(float(r["decisions"])) for r in rows)
    return {k: statistics.median(v) for k, v in counts.items() if v}


def greedy_rate(method: str, variant: str, scenario: str, episodes: int, seed: int = 0) -> float:
    """Decisions/s of a method's greedy episodes (simulation and acting, no learning), from
    freshly initialised weights: what a decision costs does not depend on their values."""
    from rampbench.config import EnvSettings
    from rampbench.evaluation import make_env, run_episode
    from rampbench.training import build_method

    agent, info = build_method(method, EnvSettings(scenario=scenario), variant or None, seed)
    env = make_env(EnvSettings(**info["env"]), agent.action_mode)
    run_episode(env, agent, seed + 999)  # first calls (kernels, allocations) not timed
    n, t0 = 0, time.perf_counter()
    for ep in range(episodes):
        row, _ = run_episode(env, agent, seed + ep)
        n += int(row["decisions"])
    return n / (time.perf_counter() - t0)


def simulation_floor(profile: str, roots: list[Path], workers: int, episodes: int) -> list[str]:
    """The grid's decisions at bare-stepping speed: what remains if learning were free; and
    with the learned policies' greedy decisions (validation, evaluation) at their own
    measured cost: what remains if only the updates were free (training's own acting,
    the replay and the counterfactual copies of evaluation still left out)."""
    from training_speed import bare  # benchmarks run as scripts

    per_episode = decisions_per_episode(roots)
    p = PROFILES[profile]
    rate = {scenario: bare(scenario, episodes, seed=0) for scenario in per_episode}
    greedy: dict[tuple[str, str, str], float] = {}
    seconds = acting = 0.0
    for job in reproduce_grid(profile):
        if job.scenario not in rate:
            continue
        reference = isinstance(job, EvalJob)
        n_greedy = job.episodes if reference or isinstance(job, ConditionJob) else 0
        n_train = 0 if n_greedy else job.episodes
        n_greedy = n_greedy or greedy_episodes(job, p)
        seconds += (n_train + n_greedy) * per_episode[job.scenario] / rate[job.scenario]
        if reference:  # the references' acting is cheap rules: counted as bare stepping
            continue
        key = (job.method, job.variant, job.scenario)
        if key not in greedy:
            greedy[key] = greedy_rate(*key, episodes)
        extra = max(0.0, 1 / greedy[key] - 1 / rate[job.scenario])
        acting += n_greedy * per_episode[job.scenario] * extra
    rates = ", ".join(f"{k} {1000 / v:.1f} ms" for k, v in sorted(rate.items()))
    costs = ", ".join(
        f"{m}{'+' + v if v else ''} {1000 / g:.1f}" for (m, v, sc), g in sorted(greedy.items())
        if sc == "cut-in"
    )  # fmt: skip
    return [
        f"simulation alone (every decision of the grid at bare-stepping speed — {rates} per"
        f" decision, {', '.join(f'{k} {v:.0f}' for k, v in sorted(per_episode.items()))}"
        f" decisions per episode — no learning, {workers} perfectly scaling workers):"
        f" **{seconds / 3600 / workers:.1f} h**",
        f"simulation and the learned policies' greedy decisions (validation and evaluation"
        f" at each configuration's measured greedy cost, cut-in ms per decision: {costs};"
        f" training's acting, replay and updates and evaluation's counterfactual copies"
        f" left out): **{(seconds + acting) / 3600 / workers:.1f} h**",
    ]


def measured_reproduce(profile: str, roots: list[Path]) -> list[str]:
    """What ``rampbench reproduce`` logged (``reproduce.json``) for this profile's roots."""
    lines = []
    for root in roots:
        log = root / "reproduce.json"
        if not log.exists():
            continue
        runs = [r for r in json.loads(log.read_text(encoding="utf-8")) if r["profile"] == profile]
        if runs:
            hours = sum(r["wall_time_s"] for r in runs) / 3600
            # an invocation stopped part-way counts up to its last finished job
            stopped = sum(not r.get("finished", True) for r in runs)
            lines.append(
                f"measured by `rampbench reproduce` in `{root.as_posix()}`: **{hours:.2f} h** over"
                f" {len(runs)} invocation(s) ({stopped} stopped part-way),"
                f" {sum(r['ran'] for r in runs)} jobs run,"
                f" {sum(r['failed'] for r in runs)} failed; workers"
                f" {', '.join(sorted({str(r['workers']) for r in runs}))}"
            )
    return lines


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
    parser.add_argument(
        "--timed-at",
        default="",
        help="comma-separated commits: price jobs from the runs and evaluations made there"
        " (one session's on one machine; jobs untimed there from the rest, and said so)",
    )
    parser.add_argument(
        "--seed-batch",
        type=int,
        default=None,
        help="seeds trained together, every method [the profile's, per method]",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    commits = tuple(c for c in args.timed_at.split(",") if c) or None
    size, per_method = PROFILES[args.profile].seed_batch_sizes(args.seed_batch)
    batches = f"seed batches of {size}" + "".join(f", {m} {n}" for m, n in per_method.items())
    priced, notes, train = price_grid(args.profile, args.roots, commits, args.seed_batch)
    wall, notes = makespan(priced, args.workers, notes)
    notes += measured_reproduce(args.profile, args.roots)
    if args.bare_episodes:
        notes += simulation_floor(args.profile, args.roots, args.workers, args.bare_episodes)
    lines = [
        f"## Estimated `make reproduce PROFILE={args.profile}`"
        " (`benchmarks/estimate_reproduce.py`)",
        "",
        f"from the timed runs under {', '.join(f'`{r.as_posix()}`' for r in args.roots)};"
        f" {args.workers} workers, longest job first; {batches}",
        "",
        f"- estimated wall time: **{wall / 3600:.1f} h**",
        *[f"- {n}" for n in notes],
        "",
        "training cost per decision: each timed run's learning episodes, their wall time over"
        " their decisions (simulation, acting, replay and updates); the median over runs",
        "",
        *cost_table(priced, train),
    ]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
