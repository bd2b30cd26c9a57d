"""One path for a run, whatever starts it (``rampbench train``, the local pool, Ray):
train (resumable) → select → evaluate → ``DONE``.

A run is complete only when its evaluation is: ``DONE`` is written after
``eval_summary.json``. An interrupted evaluation (a partial ``eval_episodes.csv``, no
summary) restarts from scratch on the next call; a finished one is never redone.
Re-evaluations of a run under other conditions go to another folder (``out_dir``) and
leave the run folder untouched.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from rampbench import shared_parts
from rampbench.config import EVAL_SEED_START, EnvSettings, EvalSettings
from rampbench.evaluation import ProgressHook, evaluate, finish_evaluation, start_evaluation
from rampbench.files import mark_finished, write_text
from rampbench.seed_batch import BatchProgressHook, train_seeds
from rampbench.training import ProgressHook as TrainProgressHook
from rampbench.training import TrainingError, load_run
from rampbench.variants import resolve

FIGURE_TRACES = 3  # evaluation traces kept where the report draws from


def kept_traces(scenario: str, method: str, variant: str = "", condition: str = "medium") -> int:
    """Evaluation traces a run or reference evaluation keeps: only those the report
    draws (``report.figures.fig5_traces``: PER-HRL's cut-in runs, then the rule-based
    cut-in reference). Any other episode's trace comes back from the policy and the
    seed (``rampbench evaluate --run DIR --out DIR2``)."""
    drawn = (
        scenario == "cut-in"
        and condition == "medium"
        and ((method == "per-hrl" and not variant) or method == "rule-based")
    )
    return FIGURE_TRACES if drawn else 0


def evaluate_run(
    folder: Path,
    episodes: int,
    seed: int = EVAL_SEED_START,
    out_dir: Path | None = None,
    env_overrides: dict | None = None,
    traces: int = 3,
    progress: ProgressHook | None = None,
) -> dict:
    """Greedy evaluation of a run's selected policy; returns the summary.

    Without ``out_dir`` the evaluation goes into the run folder (when it has none yet;
    a partial one is cleared first) and ``DONE`` follows it. With ``out_dir`` it goes
    there and the run folder is only read. ``env_overrides`` (density, obstacle,
    sensing) change the condition; the summary records it and the run it came from."""
    agent, config = load_run(folder)
    target = folder if out_dir is None else out_dir
    start_evaluation(target)
    env = EnvSettings.overridden(config["env_settings"], env_overrides)
    settings = EvalSettings(
        method=config["method"], env=env, episodes=episodes, seed=seed, traces=traces
    )
    t0 = time.perf_counter()
    _, result = evaluate(
        agent, settings, out_dir=target, progress=progress, variant=config["variant"]
    )
    result.update(
        # the run as scenario/method/seed: no machine's paths in results
        train_seed=config["seed"], profile=config["profile"], run="/".join(folder.parts[-3:]),
        wall_time_s=round(time.perf_counter() - t0, 1),
    )  # fmt: skip
    finish_evaluation(target, result, done=out_dir is None)
    return result


def complete_run(
    method: str,
    env_settings: EnvSettings,
    folder: Path,
    *,
    eval_episodes: int,
    evaluate_after: bool = True,
    train_progress: TrainProgressHook | None = None,
    eval_progress: ProgressHook | None = None,
    **train_kwargs,
) -> dict | None:
    """Train (or resume) the run in ``folder`` and evaluate it; returns the evaluation
    summary (None when ``evaluate_after`` is off or the run was complete already).
    :func:`complete_runs` with one seed."""
    seed = train_kwargs.pop("seed", 0)
    hook = None if train_progress is None else (lambda k, d, n, row: train_progress(d, n, row))
    (result,) = complete_runs(method, env_settings, [folder], [seed], eval_episodes=eval_episodes,
                              evaluate_after=evaluate_after, train_progress=hook,
                              eval_progress=eval_progress, **train_kwargs)  # fmt: skip
    if isinstance(result, TrainingError):
        raise result
    return result


def complete_runs(
    method: str,
    env_settings: EnvSettings,
    folders: list[Path],
    seeds: list[int],
    *,
    eval_episodes: int,
    evaluate_after: bool = True,
    train_progress: BatchProgressHook | None = None,
    eval_progress: ProgressHook | None = None,
    **train_kwargs,
) -> list[dict | None | TrainingError]:
    """Train (or resume) the runs in ``folders`` (one per seed, one configuration)
    together (:func:`rampbench.seed_batch.train_seeds`), then evaluate each; per run,
    its evaluation summary, None (not evaluated, or complete already), or the error
    that stopped its training (the other runs go on)."""
    requested = env_settings.model_copy(update=resolve(train_kwargs.get("variant"))["env"])
    results: list[dict | None | TrainingError] = [None] * len(folders)
    todo = []
    for k, folder in enumerate(folders):
        _refuse_other_shared_parts(folder, requested.reward)
        if (folder / "eval_summary.json").exists():  # evaluated; DONE may be what a kill cut
            write_text(folder / "DONE", "done\n")
            mark_finished(folder)
        else:
            todo.append(k)
    errors = train_seeds(method, env_settings, [folders[k] for k in todo],
                         [seeds[k] for k in todo], progress=None if train_progress is None
                         else (lambda i, d, n, row: train_progress(todo[i], d, n, row)),
                         **train_kwargs)  # fmt: skip
    traces = kept_traces(env_settings.scenario, method, train_kwargs.get("variant") or "")
    for k, error in zip(todo, errors, strict=True):
        if error is not None:
            results[k] = error
        elif evaluate_after:
            results[k] = evaluate_run(folders[k], eval_episodes, traces=traces,
                                      progress=eval_progress)  # fmt: skip
        else:  # trained and selected is complete
            mark_finished(folders[k])
    return results


def _refuse_other_shared_parts(folder: Path, reward: str) -> None:
    """A run made on another traffic model, planner or eq. 7 than the one asked for
    (``reward``: the requested settings' version, a variant's own included) is neither
    continued nor counted as done: a resumed run would mix two versions, and a finished
    one would sit in tables beside runs of the current parts (the defect: `train
    --resume` answered "trained" for a reward-v2 run when v3 was asked for)."""
    path = folder / "config.json"
    if not path.exists():
        return
    try:
        recorded = shared_parts.of_run(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, AttributeError):
        return  # a damaged config is load_run's to report
    now = shared_parts.current(reward=reward)
    if recorded != now:
        raise TrainingError(
            f"{folder} was trained on {shared_parts.describe(recorded)}, this code runs "
            f"{shared_parts.describe(now)}: move the folder away to train it again"
        )
