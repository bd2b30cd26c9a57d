"""Greedy evaluation of a method on held-out seeds: per-episode rows and a summary."""

from __future__ import annotations

import copy
import csv
import io
import math
import os
import shutil
import subprocess
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

from rampbench import metrics, trace_files
from rampbench.agents.base import Method
from rampbench.config import EvalSettings
from rampbench.control.planner import PLANNER_VERSION
from rampbench.files import (
    append_row,
    mark_finished,
    mark_unfinished,
    row_cell,
    write_json,
    write_text,
)
from rampbench.runtime import keep_freed_memory
from rampbench.scenarios import ENV_IDS, REWARD_COMPONENTS, RampEnv, make
from rampbench.scenarios.ramp_env import deep_update
from rampbench.scenarios.trace import Trace
from rampbench.traffic.flow import TRAFFIC_VERSION

ProgressHook = Callable[[int, dict], None]


def make_env(settings_env, action_mode: str, extra: dict | None = None) -> RampEnv:
    """The environment of an :class:`~rampbench.config.EnvSettings` for a method (and the
    process set up to run it: :func:`~rampbench.runtime.keep_freed_memory`)."""
    keep_freed_memory()
    config = settings_env.env_config(action_mode)
    if extra:
        deep_update(config, copy.deepcopy(extra))
    return make(settings_env.scenario, config)


@dataclass
class Played:
    """What one episode left: the last step's ``info``, whether it ended (or was cut
    short by ``max_decisions``), its decisions and its return, whole and by eq. 7's
    terms."""

    info: dict
    done: bool
    decisions: int
    reward: float
    reward_parts: dict[str, float]


class Episode:
    """One episode being played, a decision at a time: reset on ``seed`` at creation;
    :meth:`step` takes the decision's action. :func:`play_episode` drives one with the
    method's own actions; a seed batch (``rampbench.seed_batch``) drives many, its
    actions chosen together. ``observe(obs, action, reward, next_obs, terminated,
    truncated, info)`` receives every transition (a learner's), and what it returns, if
    anything, goes to ``stats``; ``before_step(obs, action)`` and ``after_step(reward,
    info)`` let a caller watch."""

    def __init__(
        self,
        env: RampEnv,
        method: Method,
        seed: int,
        observe: Callable[..., dict | None] | None = None,
        stats: list[dict] | None = None,
        before_step: Callable[[dict, Any], None] | None = None,
        after_step: Callable[[float, dict], None] | None = None,
    ) -> None:
        self.env, self.observe, self.stats = env, observe, stats
        self.before_step, self.after_step = before_step, after_step
        self.obs, self.info = env.reset(seed=seed)
        method.reset()
        if method.privileged:
            method.bind(env.unwrapped)
        self.parts = dict.fromkeys(REWARD_COMPONENTS, 0.0)
        self.total, self.decisions, self.done = 0.0, 0, False

    def step(self, action) -> None:
        if self.before_step is not None:
            self.before_step(self.obs, action)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        if self.observe is not None:
            result = self.observe(self.obs, action, reward, next_obs, terminated, truncated, info)
            if result and self.stats is not None:
                self.stats.append(result)
        if self.after_step is not None:
            self.after_step(float(reward), info)
        self.obs, self.info = next_obs, info
        self.total += reward
        self.decisions += 1
        for k, v in info["rewards"].items():
            self.parts[k] += v
        self.done = terminated or truncated

    def played(self) -> Played:
        return Played(self.info, self.done, self.decisions, self.total, self.parts)


def play_episode(
    env: RampEnv,
    method: Method,
    seed: int,
    deterministic: bool = True,
    learn: bool = False,
    stats: list[dict] | None = None,
    before_step: Callable[[dict, Any], None] | None = None,
    after_step: Callable[[float, dict], None] | None = None,
    max_decisions: int | None = None,
) -> Played:
    """The one episode loop (training, validation, evaluation, render, diagnose): reset
    on ``seed``, act, step until the episode ends (or ``max_decisions``). With ``learn``
    the method observes every transition and its training statistics go to ``stats``;
    ``before_step(obs, action)`` and ``after_step(reward, info)`` let a caller watch."""
    episode = Episode(env, method, seed, method.observe if learn else None, stats,
                      before_step, after_step)  # fmt: skip
    while not episode.done and (max_decisions is None or episode.decisions < max_decisions):
        episode.step(method.act(episode.obs, deterministic=deterministic))
    return episode.played()


class EpisodeRecord:
    """What an episode's metrics row needs beyond its end: every lane-change start (its
    true gaps, and eq. 7's verdict) and the continuous level's outputs, if the method
    has one; its hooks go to :class:`Episode` (or :func:`play_episode`)."""

    def __init__(self, method: Method) -> None:
        self.method = method
        self.starts: list[dict] = []
        self.actor: list[float] = []

    def before_step(self, obs, action) -> None:
        output = self.method.actor_output()
        if output is not None:
            self.actor.append(float(output))

    def after_step(self, reward: float, info: dict) -> None:
        if info.get("lane_change_start"):
            self.starts.append(info["lane_change_start"])

    def row(self, env: RampEnv, seed: int, played: Played) -> dict:
        """The episode's metrics row."""
        info = played.info
        trace = env.trace
        row: dict = {"seed": seed, "outcome": info["outcome"], "reason": info["reason"]}
        if trace is not None:
            row.update(
                metrics.episode_metrics(
                    trace.ego(), trace.others(), info["outcome"], trace.counterfactual()
                )
            )
        row["reward"] = played.reward
        row.update({f"reward_{k}": v for k, v in played.reward_parts.items()})
        row["decisions"] = played.decisions
        row.update(safety_columns(self.starts, self.actor))
        return row


def run_episode(
    env: RampEnv,
    method: Method,
    seed: int,
    deterministic: bool = True,
    learn: bool = False,
    stats: list[dict] | None = None,
) -> tuple[dict, Trace | None]:
    """Play one episode (:func:`play_episode`); returns its metrics row and its trace."""
    record = EpisodeRecord(method)
    played = play_episode(env, method, seed, deterministic, learn, stats,
                          before_step=record.before_step, after_step=record.after_step)  # fmt: skip
    return record.row(env, seed, played), env.trace


def safety_columns(starts: list[dict], actor: list[float]) -> dict:
    """What an episode's lane changes cost in safety, and where its actor sat: the
    starts, those unsafe by eq. 7's rule (a true target-lane gap under 5 m or a closing
    TTC under 2 s; ``EpisodeReward.is_unsafe_start``), the shortest true gap any start
    went into (NaN: no start, or nobody in the target lane), and the range of the
    continuous level's output in [-1, 1] (NaN: no such level, or exploring)."""
    gaps = [g for s in starts for g in (s["lead_gap"], s["lag_gap"]) if not math.isnan(g)]
    return {
        "lane_change_starts": len(starts),
        "unsafe_starts": sum(bool(s.get("unsafe")) for s in starts),
        "min_start_gap_m": min(gaps) if gaps else math.nan,
        "actor_min": min(actor) if actor else math.nan,
        "actor_max": max(actor) if actor else math.nan,
    }


def write_trace(trace: Trace, path: Path) -> None:
    """A trace as its tables (ego, neighbours, counterfactual traffic) next to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tables = [("ego", trace.ego()), ("others", trace.others())]
    counterfactual = trace.counterfactual()
    if counterfactual is not None:
        tables.append(("counterfactual", counterfactual))
    for name, table in tables:
        trace_files.write_table(trace_files.table_path(path, name), table)


class EvaluationExistsError(FileExistsError):
    """The target folder holds a finished evaluation already."""


# what an evaluation writes in its folder (a run folder's own, or a folder of its own)
EVALUATION_FILES = ("eval_episodes.csv", "eval_episodes.csv.tmp", "eval_summary.json.tmp")


def start_evaluation(target: Path) -> None:
    """The one restart rule of an evaluation, whoever starts it: finished once its
    ``eval_summary.json`` is written, and then never written over
    (:class:`EvaluationExistsError`); rows, temporaries and traces without a summary are
    what an interrupted one left, and they go, so that it starts again."""
    if (target / "eval_summary.json").exists():
        raise EvaluationExistsError(f"{target / 'eval_summary.json'} exists; choose another --out")
    for stale in EVALUATION_FILES:
        (target / stale).unlink(missing_ok=True)
    shutil.rmtree(target / "traces", ignore_errors=True)
    mark_unfinished(target)


def finish_evaluation(target: Path, summary: dict, done: bool = False) -> None:
    """The one end of an evaluation, whoever started it (:func:`start_evaluation`): its
    summary, then (``done``: ``target`` is the run's own folder) the run's ``DONE``, and
    the folder is no longer hidden from git."""
    write_json(target / "eval_summary.json", summary)
    if done:
        write_text(target / "DONE", "done\n")
    mark_finished(target)


class CsvRows:
    """Rows appended (and flushed) as episodes finish, renamed into place on close."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.tmp = path.with_name(path.name + ".tmp")
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.tmp, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer: csv.DictWriter | None = None

    def write(self, row: dict) -> None:
        if self._writer is None:
            self._writer = csv.DictWriter(self._fh, fieldnames=list(row))
            self._writer.writeheader()
        line = io.StringIO(newline="")
        csv.DictWriter(line, fieldnames=self._writer.fieldnames).writerow(
            {k: row_cell(v) for k, v in row.items()}
        )
        append_row(self._fh, line.getvalue(), "evaluation_row")

    def close(self) -> None:
        self._fh.close()
        os.replace(self.tmp, self.path)


def evaluate(
    method: Method,
    settings: EvalSettings,
    out_dir: Path | None = None,
    progress: ProgressHook | None = None,
    env_extra: dict | None = None,
    variant: str = "",
) -> tuple[list[dict], dict]:
    """Greedy episodes on seeds ``settings.seed ...``; returns (rows, summary);
    ``variant`` is recorded in the summary (the caller has applied it)."""
    commit = git_commit()  # the code as it is when the evaluation starts
    # evaluation measures the counterfactual ΔV (training logs keep the observed one)
    env = make_env(
        settings.env, method.action_mode, {"counterfactual_dv": True, **(env_extra or {})}
    )
    rows: list[dict] = []
    sink = CsvRows(out_dir / "eval_episodes.csv") if out_dir is not None else None
    try:
        for i in range(settings.episodes):
            seed = settings.seed + i
            row, trace = run_episode(env, method, seed, deterministic=True)
            row = {"episode": i, **row}
            rows.append(row)
            if sink is not None and out_dir is not None:
                sink.write(row)
                if trace is not None and i < settings.traces:
                    write_trace(trace, out_dir / "traces" / f"seed{seed}")
            if progress is not None:
                progress(i + 1, row)
    finally:
        if sink is not None:
            sink.close()
    result = summary(method.name, settings, rows, variant)
    result["git_commit"] = commit
    return rows, result


CODE_PATHS = ("rampbench", "baselines", "pyproject.toml")


def git_commit() -> str:
    """The commit of the code that produced a result ("-dirty" with local changes to the
    code; result files do not count)."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
            cwd=here.parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def summary(
    method_name: str, settings: EvalSettings, rows: Iterable[dict], variant: str = ""
) -> dict:
    """An evaluation's ``eval_summary.json`` (rates in %; ``docs/metrics.md``), with the
    settings that made it."""
    rows = list(rows)
    agg = metrics.summarize(rows)
    n = len(rows)
    lo, hi = metrics.proportion_ci(agg["success_rate"] * n / 100.0, n)
    return {
        "method": method_name,
        "scenario": settings.env.scenario,
        "variant": variant,
        "episodes": n,
        "success_rate": agg["success_rate"],
        "success_rate_ci95": [lo, hi],
        "collision_rate": agg["collision_rate"],
        "timeout_rate": agg["timeout_rate"],
        "off_road_rate": agg["off_road_rate"],
        "speed_impact_kmh": agg["speed_impact_kmh"],
        "episodes_with_dv": int(agg["episodes_with_dv"]),
        "speed_impact_observed_kmh": agg["speed_impact_observed_kmh"],
        "speed_impact_lane_kmh": agg["speed_impact_lane_kmh"],
        "episodes_with_observed_dv": int(agg["episodes_with_observed_dv"]),
        "merge_speed_deficit_kmh": agg["merge_speed_deficit_kmh"],
        "lane_changes_with_dv": int(agg["lane_changes_with_dv"]),
        "lane_changes_nobody_behind": int(agg["lane_changes_nobody_behind"]),
        "episodes_without_lane_change": int(agg["episodes_without_lane_change"]),
        "mean_speed_kmh": agg["mean_speed_kmh"],
        "lane_changes_per_episode": agg["lane_changes_per_episode"],
        "time_to_goal_s": agg["time_to_goal_s"],
        "min_ttc_s": agg["min_ttc_s"],
        "max_abs_jerk": agg["max_abs_jerk"],
        "reward": agg["reward"],
        "traffic_version": TRAFFIC_VERSION,
        "planner_version": PLANNER_VERSION,
        "reward_version": settings.env.reward,
        "condition": settings.env.condition,
        "density": settings.env.density,
        "obstacle": settings.env.obstacle,
        "sensing": settings.env.sensing,
        "seed": settings.seed,
        "env_id": ENV_IDS[settings.env.scenario],
        "highway_env_version": version("highway-env"),
        "rampbench_version": version("rampbench"),
        "git_commit": git_commit(),
    }
