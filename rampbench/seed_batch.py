"""Seeds trained together: S runs of one configuration in one process, their learners'
tensor work shared (``docs/scaling.md``, "Seed batches").

Each seed is still its own run — its run folder, rows, validations, checkpoints and
selection are written by :class:`rampbench.training.Run`, exactly as when it trains
alone, and a run folder does not say how it was trained (but for its wall times). What
the seeds share: their environments step in turn in this process, one decision each per
tick; their greedy choices come from one forward pass, and their gradient updates are
one forward, backward and optimizer step for every seed whose update is due
(``Method.batched``: the method's batched learner; a method without one trains its
seeds one after the other). Per seed the order of everything is the single-seed one —
act, step, store, update when due, and at an episode's end the row, validation and
checkpoint — so a seed's random streams are the ones it has alone, and its numbers
differ from its single-seed run only by float rounding (a batched product sums in
another order).

A seed that ends early — its budget done, or a loss that is not finite (its run stops
as a single run does, its last checkpoint kept) — leaves the batch; the rest go on.
A kill loses nothing a single run would not: every seed resumes from its own last
checkpoint, wherever the others are.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from rampbench.agents.base import get_method
from rampbench.config import EnvSettings
from rampbench.evaluation import Episode, EpisodeRecord
from rampbench.training import Run, TrainingError, train

# a hook per seed: (seed index in the batch, episodes done, total, row)
BatchProgressHook = Callable[[int, int, int, dict], None]


@dataclass
class _Seat:
    """One seed's place in the batch: its run, and the episode it is playing."""

    run: Run
    episode: Episode | None = None
    record: EpisodeRecord | None = None
    stats: list[dict] = field(default_factory=list)
    started: float = 0.0
    due: bool = False


def train_seeds(
    method: str,
    env_settings: EnvSettings,
    outs: list[Path],
    seeds: list[int],
    episodes: int = 1500,
    variant: str | None = None,
    profile: str = "custom",
    resume: bool = False,
    checkpoint_every: int = 50,
    method_config: dict | None = None,
    progress: BatchProgressHook | None = None,
    validate_every: int = 0,
    validate_episodes: int = 20,
    tensorboard: Path | None = None,
) -> list[TrainingError | None]:
    """Train the runs ``outs`` (one per seed of ``seeds``) of one configuration together;
    per run, None when it is trained, or the error that stopped it (the others go on).
    Every argument means what it means to :func:`rampbench.training.train`."""
    if len(outs) != len(seeds):
        raise ValueError("train_seeds: one run folder per seed")

    def hook(k: int):
        return None if progress is None else (lambda d, n, row: progress(k, d, n, row))

    common = dict(episodes=episodes, variant=variant, profile=profile, resume=resume,
                  checkpoint_every=checkpoint_every, method_config=method_config,
                  validate_every=validate_every, validate_episodes=validate_episodes,
                  tensorboard=tensorboard)  # fmt: skip
    errors: list[TrainingError | None] = [None] * len(outs)
    pending = [k for k, out in enumerate(outs) if not (out / "selection.json").exists()]
    if len(outs) < 2 or get_method(method).batched is None:
        for k in pending:  # alone, one after the other: the single-seed path
            try:
                train(method, env_settings, outs[k], seeds[k], progress=hook(k), **common)  # type: ignore[arg-type]
            except TrainingError as exc:
                errors[k] = exc
        return errors
    seats: dict[int, _Seat] = {}
    try:
        for k in pending:
            seats[k] = _Seat(Run(method, env_settings, outs[k], seeds[k], progress=hook(k),
                                 seed_batch=list(seeds), **common))  # type: ignore[arg-type]  # fmt: skip
        if seats:
            _play(seats, len(outs), errors)
    finally:
        for seat in seats.values():
            seat.run.close()
    return errors


def _play(seats: dict[int, _Seat], size: int, errors: list[TrainingError | None]) -> None:
    """Tick by tick until every seat's run is trained or stopped. The batch keeps its
    ``size`` slots throughout (a seed done, stopped, or finished before a resume leaves
    its slot idle): a seed's floats then never depend on how many seeds are left with it
    (torch reduces a batch of one with other kernels than a batch of several), so a
    batch killed anywhere and resumed writes the files of one never killed."""
    active = list(seats)
    agents = [seats[k].run.agent if k in seats else None for k in range(size)]
    batch = type(next(a for a in agents if a is not None)).batched(agents)
    while active:
        for k in active:
            seat = seats[k]
            if seat.episode is None:
                run = seat.run
                run.agent.schedule(run.episode, run.episodes)
                seat.record = EpisodeRecord(run.agent)
                seat.stats, seat.started = [], time.perf_counter()
                seat.episode = Episode(run.env, run.agent, run.episode_seed(),
                                       observe=_remember(seat), before_step=seat.record.before_step,
                                       after_step=seat.record.after_step)  # fmt: skip
        observations = [seats[k].episode.obs if k in active else None for k in range(size)]  # type: ignore[union-attr]
        actions = batch.act(observations)
        for k in active:
            seats[k].episode.step(actions[k])  # type: ignore[union-attr]
        due = [k for k in active if seats[k].due]
        stopped: set[int] = set()
        if due:
            for k, result in batch.learn(due).items():
                seat = seats[k]
                seat.due = False
                if "error" in result:
                    errors[k] = seat.run.diverged(FloatingPointError(result["error"]))
                    stopped.add(k)
                else:
                    seat.stats.append(result)
        for k in active:
            seat = seats[k]
            if k in stopped or not seat.episode.done:  # type: ignore[union-attr]
                continue
            batch.sync(k)  # the run's validation and files read the learner itself
            run = seat.run
            row = seat.record.row(run.env, run.episode_seed(), seat.episode.played())  # type: ignore[union-attr]
            run.record(row, seat.stats, seat.started)
            seat.episode = None
            if run.done:
                run.close()
                run.select()
                stopped.add(k)
        if stopped:
            batch.leave(sorted(stopped))
            active = [k for k in active if k not in stopped]


def _remember(seat: _Seat) -> Callable[..., None]:
    """The episode's transition hook: the learner stores it; its update waits for the
    batch's."""

    def observe(obs, action, reward, next_obs, terminated, truncated, info) -> None:
        remember = seat.run.agent.remember  # type: ignore[attr-defined]
        seat.due = remember(obs, action, reward, next_obs, terminated, truncated, info)

    return observe
