"""The shared training loop: run folder, per-episode rows, checkpoints, exact resume.

Run folder (``docs/commands.md``): ``config.json`` (resolved config, versions, commit),
``train_episodes.csv`` (a row per finished episode, flushed at once),
``validation.csv`` (greedy validation every ``validate_every`` episodes),
``policy.pt`` (the selected weights, see below), ``last_policy.pt`` (the weights at the
end of training), ``selection.json`` (which weights, written last: the run is trained).
The evaluation and ``DONE`` follow in :mod:`rampbench.runs`.

Resume state lives outside the run folder (:mod:`rampbench.resume_state`, under
``$RAMPBENCH_RESUME_DIR``, by default the user's cache): ``checkpoint.pt`` (everything
to resume: method state with replay and random states, the episode count; written
atomically every ``checkpoint_every`` episodes and at the end) and ``best_policy.pt``
(the best validated weights so far). A PER-HRL checkpoint holds its replay buffer, some
470 MB, which no reader of a results root needs; it goes once the run is selected.

Policy selection (ours; the paper does not say which weights it evaluates): every
``validate_every`` training episodes the greedy policy plays the same
``validate_episodes`` validation episodes (seeds from ``VALIDATION_SEED_START``,
disjoint from the training seeds and from the evaluation seeds); the weights with the
best validation success rate (ties: higher mean return, then the earlier episode) are
``policy.pt``. Value-based learners on this task can collapse late in training (our
first PER-HRL paper run fell from 66 % to 1 % training success between episodes 900
and 1 500); selecting on held-out validation episodes is the usual guard (SB3's
``EvalCallback`` best model) and is applied to every method alike. Without validation
(``validate_every=0``) ``policy.pt`` is the last weights.

Resuming loads the checkpoint, cuts ``train_episodes.csv`` back to the episodes it
covers and carries on; because every episode's traffic comes from its seed and every
random state of the learner is in the checkpoint, a resumed run equals an uninterrupted
one (but for wall-time columns).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import shutil
import time
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import torch

from rampbench.agents.base import Method, get_method
from rampbench.agents.common import torch_save
from rampbench.config import EVAL_SEED_START, VALIDATION_SEED_START, EnvSettings
from rampbench.evaluation import git_commit, make_env, run_episode
from rampbench.files import (
    append_row,
    file_sha256,
    mark_unfinished,
    row_cell,
    write_bytes,
    write_json,
    write_text,
)
from rampbench.resume_state import drop_resume_state, resume_folder
from rampbench.scenarios import ENV_IDS
from rampbench.variants import method_overrides, resolve

WALL_COLUMNS = ("wall_time_s", "episode_time_s")
ProgressHook = Callable[[int, int, dict], None]


class TrainingError(RuntimeError):
    """Training cannot go on (diverged, or the run folder is not resumable)."""


def train_seed(run_seed: int, episode: int) -> int:
    """Seed of a training episode: always below the evaluation seeds."""
    return (run_seed * 1_000_003 + episode) % EVAL_SEED_START


def run_name(method: str, variant: str | None) -> str:
    return f"{method}+{variant}" if variant else method


def run_dir(root: Path, scenario: str, method: str, variant: str | None, seed: int) -> Path:
    return root / scenario / run_name(method, variant) / f"seed{seed}"


class Curves:
    """Training curves as TensorBoard event files (the optional extra ``tensorboard``),
    one scalar per episode as Stable-Baselines3 and CleanRL write them: ``train/...``
    per training episode, ``validation/...`` per validation, x = episodes done."""

    SCALARS = ("reward", "decisions", "epsilon", "loss", "updates")

    def __init__(self, log_dir: Path, start: int) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:
            raise TrainingError(
                "--tensorboard needs TensorBoard: pip install 'rampbench[tensorboard]'"
            ) from exc
        # purge_step: a resumed run drops the events past its checkpoint, as its rows
        self.writer = SummaryWriter(log_dir=str(log_dir), purge_step=start or None)

    def episode(self, done: int, row: dict) -> None:
        self.writer.add_scalar("train/success", float(row["outcome"] == "success"), done)
        self.writer.add_scalar("train/collision", float(row["outcome"] == "collision"), done)
        for key in self.SCALARS:
            value = row.get(key)
            if isinstance(value, int | float) and math.isfinite(value):
                self.writer.add_scalar(f"train/{key}", float(value), done)

    def validation(self, done: int, result: dict) -> None:
        for key in ("success_rate", "mean_return"):
            if key in result:
                self.writer.add_scalar(f"validation/{key}", float(result[key]), done)

    def close(self) -> None:
        self.writer.close()


def unfinished(out: Path) -> bool:
    """Whether ``out`` holds a run that started training and has not been selected (its
    rows come before any checkpoint)."""
    return (out / "train_episodes.csv").exists() and not (out / "selection.json").exists()


def build_method(
    method: str, env_settings: EnvSettings, variant: str | None, seed: int,
    method_config: dict | None = None,
) -> tuple[Method, dict]:  # fmt: skip
    """The method object of a run, with the env config it is trained and evaluated in."""
    cls = get_method(method)
    overrides = resolve(variant)
    env_settings = env_settings.model_copy(update=overrides["env"])
    config = {**method_overrides(variant, cls.default_config()), **(method_config or {})}
    env = make_env(env_settings, cls.action_mode)
    agent = cls(env.observation_space, env.action_space, config=config, seed=seed)
    return agent, {"env": env_settings.model_dump(), "action_mode": cls.action_mode}


class _Rows:
    """A CSV of rows appended and flushed one by one; on resume, cut back to the rows
    that ``keep`` accepts (those the checkpoint covers)."""

    def __init__(self, path: Path, keep: Callable[[dict], bool]) -> None:
        self.path = path
        rows: list[dict] = []
        if path.exists():
            with open(path, newline="", encoding="utf-8") as fh:
                # a row cut short (the disk filled, the process was killed) is dropped
                rows = [r for r in csv.DictReader(fh) if None not in r.values() and keep(r)]
        self.fields = list(rows[0]) if rows else None
        kept = io.StringIO(newline="")
        if self.fields:
            w = csv.DictWriter(kept, fieldnames=self.fields)
            w.writeheader()
            w.writerows(rows)
        write_text(path, kept.getvalue())
        self.fh = open(path, "a", newline="", encoding="utf-8")  # noqa: SIM115

    def write(self, row: dict) -> None:
        text = io.StringIO(newline="")
        if self.fields is None:
            self.fields = list(row)
            csv.DictWriter(text, fieldnames=self.fields).writeheader()
        elif list(row) != self.fields:  # a run begun by code that wrote other columns
            raise TrainingError(
                f"{self.path} has the columns of other code ({len(self.fields)} against "
                f"{len(row)}); move the run folder away to train it again"
            )
        csv.DictWriter(text, fieldnames=self.fields).writerow(
            {k: row_cell(v) for k, v in row.items()}
        )
        append_row(self.fh, text.getvalue(), "training_row")

    def close(self) -> None:
        self.fh.close()


def train(
    method: str,
    env_settings: EnvSettings,
    out: Path,
    seed: int = 0,
    episodes: int = 1500,
    variant: str | None = None,
    profile: str = "custom",
    resume: bool = False,
    checkpoint_every: int = 50,
    method_config: dict | None = None,
    progress: ProgressHook | None = None,
    validate_every: int = 0,
    validate_episodes: int = 20,
    tensorboard: Path | None = None,
) -> Path:
    """Train one (scenario, method, variant, seed) run into ``out``; returns the folder.

    With ``validate_every`` > 0 the greedy policy is validated every that many episodes
    (and at the end) and the best validated weights become ``policy.pt``. With
    ``tensorboard`` the training and validation curves also go to TensorBoard event
    files under ``tensorboard/<scenario>/<method>[+<variant>]/seed<k>`` (the rows stay
    the record; a resumed run continues its curves from the checkpoint)."""
    run = Run(method, env_settings, out, seed, episodes, variant, profile, resume,
              checkpoint_every, method_config, progress, validate_every, validate_episodes,
              tensorboard)  # fmt: skip
    if run.trained:
        return out
    agent = run.agent
    try:
        while not run.done:
            agent.schedule(run.episode, episodes)
            stats: list[dict] = []
            started = time.perf_counter()
            row, _ = run_episode(run.env, agent, run.episode_seed(), deterministic=False,
                                 learn=True, stats=stats)  # fmt: skip
            run.record(row, stats, started)
    except FloatingPointError as exc:
        raise run.diverged(exc) from exc
    finally:
        run.close()
    run.select()
    return out


class Run:
    """One run folder being trained: its setup (or resume), the rows of its finished
    episodes, its validations, checkpoints and, at the end, the selected policy. The
    one place these happen, whether the run trains alone (:func:`train`) or with other
    seeds of its configuration (``rampbench.seed_batch``)."""

    def __init__(
        self,
        method: str,
        env_settings: EnvSettings,
        out: Path,
        seed: int,
        episodes: int,
        variant: str | None,
        profile: str,
        resume: bool,
        checkpoint_every: int,
        method_config: dict | None,
        progress: ProgressHook | None,
        validate_every: int,
        validate_episodes: int,
        tensorboard: Path | None,
        seed_batch: list[int] | None = None,
    ) -> None:
        """``seed_batch``: the seeds trained together with this one, in their slots
        (None: alone), recorded because a batch rounds floats as a batch: what
        ``rampbench verify`` retrains to reproduce the run."""
        out.mkdir(parents=True, exist_ok=True)
        self.out, self.seed, self.episodes = out, seed, episodes
        self.checkpoint_every, self.progress = checkpoint_every, progress
        self.validate_every, self.validate_episodes = validate_every, validate_episodes
        self.trained = (out / "selection.json").exists()
        if self.trained:
            return
        self.resume = resume_folder(out)
        self.checkpoint_path = self.resume / "checkpoint.pt"
        if unfinished(out) and not resume:
            raise TrainingError(f"{out} holds an unfinished run; pass --resume to continue it")
        mark_unfinished(out)  # until its evaluation (or its selection, unevaluated) ends it
        if not (out / "train_episodes.csv").exists():  # a new run: what a run of the same
            drop_resume_state(out)  # folder left before it was deleted is not its state
        self.resume.mkdir(parents=True, exist_ok=True)
        for folder in (out, self.resume):  # what a killed write left; never a real name
            for stale in folder.glob("*.tmp"):
                stale.unlink()
        for name in ("checkpoint.pt", "best_policy.pt"):  # a run started by an older
            if (out / name).exists():  # rampbench kept its resume state in its folder
                shutil.move(out / name, self.resume / name)
        agent, env_info = build_method(method, env_settings, variant, seed, method_config)
        if not agent.trainable:
            raise TrainingError(f"method {method!r} does not learn; evaluate it instead")
        self.agent = agent
        self.env = env = make_env(EnvSettings(**env_info["env"]), agent.action_mode)
        config = {
            "method": method,
            "variant": variant or "",
            "scenario": env_settings.scenario,
            "seed": seed,
            "episodes": episodes,
            "profile": profile,
            "method_config": agent.config,
            "env_settings": env_info["env"],
            "env_config": env.config,
            "env_id": ENV_IDS[env_settings.scenario],
            "checkpoint_every": checkpoint_every,
            "seed_batch": list(seed_batch or [seed]),
            "validation": {
                "every": validate_every,
                "episodes": validate_episodes if validate_every else 0,
                "seed_start": VALIDATION_SEED_START,
                "selection": "best validation success, then return" if validate_every else "last",
            },
            "versions": {
                "rampbench": version("rampbench"),
                "highway-env": version("highway-env"),
                "torch": torch.__version__,
                # the instruction set torch's CPU kernels dispatch to: the same code and
                # seeds train to other floats under another one (verify says so)
                "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
                "python": platform.python_version(),
            },
            "git_commit": git_commit(),
        }
        start = 0
        self.best: dict | None = None  # the selected policy's validation row
        if self.checkpoint_path.exists():
            state = torch.load(self.checkpoint_path, map_location="cpu", weights_only=False)
            agent.restore_checkpoint(state["method"])
            start = int(state["episodes_done"])
            self.best = state.get("best_validation")
        if not (out / "config.json").exists():
            write_json(out / "config.json", json.loads(json.dumps(config, default=str)),
                       sort_keys=True)  # fmt: skip
        elif start > 0:
            # a run continued by other code says so: config.json keeps the commit that
            # started it and lists every resume with the commit that carried it on
            recorded = json.loads((out / "config.json").read_text())
            recorded.setdefault("resumes", []).append(
                {"episode": start, "git_commit": config["git_commit"],
                 "seed_batch": config["seed_batch"]}
            )  # fmt: skip
            write_json(out / "config.json", recorded, sort_keys=True)
        self.episode = start
        self.rows = _Rows(out / "train_episodes.csv", keep=lambda r: int(r["episode"]) < start)
        self.validation = _Rows(out / "validation.csv", keep=lambda r: int(r["episode"]) <= start)
        self.curves = None if tensorboard is None else Curves(
            tensorboard / "/".join(out.parts[-3:]), start)  # fmt: skip
        self.t0 = time.perf_counter()

    @property
    def done(self) -> bool:
        return self.trained or self.episode >= self.episodes

    def episode_seed(self) -> int:
        return train_seed(self.seed, self.episode)

    def record(self, row: dict, stats: list[dict], started: float) -> None:
        """A training episode has ended: its row, and the validation and checkpoint due
        after it."""
        agent, episode = self.agent, self.episode
        losses = [s["loss"] for s in stats if "loss" in s]
        row = {
            "episode": episode,
            **row,
            "epsilon": getattr(agent, "epsilon", math.nan),
            "updates": len(losses),
            "loss": sum(losses) / len(losses) if losses else math.nan,
            "wall_time_s": time.perf_counter() - self.t0,
            "episode_time_s": time.perf_counter() - started,
        }
        self.rows.write(row)
        done = self.episode = episode + 1
        if self.curves is not None:
            self.curves.episode(done, row)
        every = self.validate_every
        if every and (done % every == 0 or done == self.episodes):
            result = {"episode": done, **validate(agent, self.env, self.validate_episodes)}
            self.validation.write(result)
            if self.curves is not None:
                self.curves.validation(done, result)
            if self.best is None or _better(result, self.best):
                self.best = result
                agent.save(self.resume / "best_policy.pt.tmp")
                os.replace(self.resume / "best_policy.pt.tmp", self.resume / "best_policy.pt")
        if done % self.checkpoint_every == 0 or done == self.episodes:
            torch_save(
                {"method": agent.checkpoint_state(), "episodes_done": done,
                 "best_validation": self.best},
                self.checkpoint_path, event="checkpoint",
            )  # fmt: skip
        if self.progress is not None:
            self.progress(done, self.episodes, row)

    def diverged(self, exc: FloatingPointError) -> TrainingError:
        return TrainingError(
            f"training episode {self.episode}: {exc}; stopped, the last good checkpoint"
            f" ({_checkpoint_episodes(self.checkpoint_path)} episodes) stays in"
            f" {self.checkpoint_path}"
        )

    def close(self) -> None:
        self.rows.close()
        self.validation.close()
        if self.curves is not None:
            self.curves.close()

    def select(self) -> None:
        """Training is over: the last weights, the selected policy, ``selection.json``."""
        out, best = self.out, self.best
        self.agent.save(out / "last_policy.pt.tmp")
        os.replace(out / "last_policy.pt.tmp", out / "last_policy.pt")
        selected = self.resume / "best_policy.pt" if best is not None else out / "last_policy.pt"
        write_bytes(out / "policy.pt", selected.read_bytes())
        write_json(
            out / "selection.json",
            {"policy": "best validation" if best is not None else "last",
             "episode": best["episode"] if best is not None else self.episodes,
             "validation": best,
             # the weights' digest stays when a lean results root drops the weights
             # (rampbench slim), so a retraining can still be checked against them
             "policy_sha256": file_sha256(out / "policy.pt")},
            sort_keys=True,
        )  # fmt: skip
        # after selection.json: until then a resume may still need them; a selected run
        # resumes nothing
        drop_resume_state(out)
        self.trained = True


def _checkpoint_episodes(path: Path) -> int:
    """How many episodes the checkpoint at ``path`` covers (0: none yet)."""
    if not path.exists():
        return 0
    return int(torch.load(path, map_location="cpu", weights_only=False)["episodes_done"])


def validate(agent: Method, env, episodes: int) -> dict:
    """Greedy play of the fixed validation episodes: success rate and mean return."""
    outcomes, returns = [], []
    for k in range(episodes):
        row, _ = run_episode(env, agent, VALIDATION_SEED_START + k, deterministic=True)
        outcomes.append(row["outcome"])
        returns.append(row["reward"])
    n = max(1, episodes)
    return {
        "success_rate": 100.0 * outcomes.count("success") / n,
        "collision_rate": 100.0 * outcomes.count("collision") / n,
        "timeout_rate": 100.0 * outcomes.count("timeout") / n,
        "mean_return": sum(returns) / n,
    }


def _better(a: dict, b: dict) -> bool:
    """Validation row ``a`` beats ``b``: more successes, then a higher mean return
    (rows read back from CSV on resume hold strings, hence the floats)."""
    ka = (float(a["success_rate"]), float(a["mean_return"]))
    kb = (float(b["success_rate"]), float(b["mean_return"]))
    return ka > kb


POLICY_FILES = {"selected": "policy.pt", "last": "last_policy.pt"}


def load_run(path: Path, policy_name: str = "selected") -> tuple[Method, dict]:
    """The trained method of a run folder and its config (for re-evaluation):
    ``policy_name`` "selected" (``policy.pt``, the validated choice) or "last" (the
    weights at the end of training, kept locally until ``rampbench slim``)."""
    config_path = path / "config.json"
    if not config_path.exists():
        raise FileNotFoundError(f"{path} is not a run folder (no config.json)")
    if policy_name not in POLICY_FILES:
        raise ValueError(f"unknown policy {policy_name!r}; choose from {', '.join(POLICY_FILES)}")
    try:
        config = json.loads(config_path.read_text(encoding="utf-8"))
        env_settings = EnvSettings(**config["env_settings"])
        method, method_config, seed = config["method"], config["method_config"], config["seed"]
        expected = {"method": (method, str), "method_config": (method_config, dict),
                    "seed": (seed, int), "variant": (config.get("variant", ""), str)}  # fmt: skip
        for key, (value, kind) in expected.items():
            if not isinstance(value, kind) or isinstance(value, bool):
                raise TypeError(f"{key} is {value!r}, not a {kind.__name__}")
        if seed < 0:
            raise ValueError(f"seed is {seed}, not a run seed (>= 0)")
        resolve(config.get("variant") or None)  # an unknown variant: KeyError
    except (ValueError, KeyError, TypeError) as exc:  # JSON, UTF-8, settings, keys, types
        raise ValueError(f"{config_path}: not a run's config ({_reason(exc)})") from exc
    policy = path / POLICY_FILES[policy_name]
    if not policy.exists():
        hint = "unfinished run?" if policy_name == "selected" else "not kept in committed runs"
        raise FileNotFoundError(f"{path} has no {policy.name} ({hint})")
    cls = get_method(method)
    env = make_env(env_settings, cls.action_mode)
    agent = cls(env.observation_space, env.action_space, config=method_config, seed=seed)
    try:
        agent.load(policy)
    except Exception as exc:  # noqa: BLE001 - unpickling a damaged file raises anything
        raise ValueError(f"{policy}: not a {method} policy ({_reason(exc)})") from exc
    return agent, config


def _reason(exc: BaseException) -> str:
    """An exception as one short line."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:160]}" if text else type(exc).__name__
