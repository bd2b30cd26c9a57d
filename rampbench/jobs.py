"""The job grid: (scenario x method x variant x seed) runs, on a local process pool.

Two kinds of job:

* :class:`TrainJob` trains a learning method into its run folder and evaluates it;
* :class:`EvalJob` evaluates a method that does not learn (the references) under one
  traffic condition into ``results/reference/<scenario>/<method>/<cond>``.

A job whose folder is complete is skipped, an unfinished one resumed; a failing job is
reported and the others go on. Workers are separate processes (``spawn``), each
running one job at a time with one torch thread.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

from rampbench.config import EVAL_SEED_START, PROFILES, EnvSettings, EvalSettings
from rampbench.scenarios.conditions import MIXTURE, condition_names
from rampbench.variants import CONSTANT_VARIANTS, method_overrides

# the traffic conditions every run and reference is evaluated under: the training
# mixture first (a run's own evaluation), then each named condition (scenarios.conditions)
REFERENCE_CONDITIONS = tuple(condition_names())


def _run_folder(root: Path, scenario: str, method: str, variant: str, seed: int) -> Path:
    from rampbench.training import run_dir

    return run_dir(root / "runs", scenario, method, variant or None, seed)


@dataclass(frozen=True)
class TrainJob:
    scenario: str
    method: str
    variant: str
    seed: int
    episodes: int
    eval_episodes: int
    profile: str
    runs: str = "runs"  # the folder of run folders under the grid's root
    # what `rampbench train` may set for a single run; the grid's defaults otherwise
    # (condition None: density and obstacle as given)
    condition: str | None = MIXTURE
    density: str = "medium"
    obstacle: bool = False
    checkpoint_every: int = 50
    validate_every: int | None = None  # None: the profile's
    validate_episodes: int | None = None  # None: the profile's
    evaluate: bool = True  # False: trained and selected is complete
    resume: bool = True  # False: an unfinished run folder is an error, as in `train`
    tensorboard: str | None = None  # also write the curves as TensorBoard events here

    def folder(self, root: Path) -> Path:
        from rampbench.training import run_dir

        return run_dir(root / self.runs, self.scenario, self.method, self.variant or None,
                       self.seed)  # fmt: skip

    def complete(self, root: Path) -> bool:
        f = self.folder(root)
        if not self.evaluate:
            return (f / "selection.json").exists()
        return (f / "DONE").exists() and (f / "eval_summary.json").exists()

    def label(self) -> str:
        name = f"{self.method}+{self.variant}" if self.variant else self.method
        return f"train {self.scenario} {name} seed{self.seed}"


@dataclass(frozen=True)
class EvalJob:
    scenario: str
    method: str
    condition: str
    episodes: int
    variant: str = ""  # the constant policies' pairs, the privileged driver's blind form

    @property
    def name(self) -> str:
        return f"{self.method}+{self.variant}" if self.variant else self.method

    def folder(self, root: Path) -> Path:
        return root / "reference" / self.scenario / self.name / self.condition

    def complete(self, root: Path) -> bool:
        return (self.folder(root) / "eval_summary.json").exists()

    def label(self) -> str:
        return f"evaluate {self.scenario} {self.name} {self.condition}"


@dataclass(frozen=True)
class ConditionJob:
    """Evaluate a finished training run under a named traffic condition into
    ``<run>/conditions/<condition>/``."""

    scenario: str
    method: str
    variant: str
    seed: int
    condition: str
    episodes: int

    def run_folder(self, root: Path) -> Path:
        return _run_folder(root, self.scenario, self.method, self.variant, self.seed)

    def folder(self, root: Path) -> Path:
        return self.run_folder(root) / "conditions" / self.condition

    def complete(self, root: Path) -> bool:
        return (self.folder(root) / "eval_summary.json").exists()

    def label(self) -> str:
        name = f"{self.method}+{self.variant}" if self.variant else self.method
        return f"evaluate {self.scenario} {name} seed{self.seed} {self.condition}"


@dataclass(frozen=True)
class SeedBatchJob:
    """The training jobs of one configuration, for several seeds, trained together in
    one process (``rampbench.seed_batch``); complete when every one of them is."""

    members: tuple[TrainJob, ...]

    def folder(self, root: Path) -> Path:
        return self.members[0].folder(root)

    def complete(self, root: Path) -> bool:
        return all(j.complete(root) for j in self.members)

    def label(self) -> str:
        name = self.members[0].label().rsplit(" seed", 1)[0]
        return f"{name} seeds {','.join(str(j.seed) for j in self.members)}"


Job = TrainJob | EvalJob | ConditionJob | SeedBatchJob


def seed_batches(jobs: Iterable[Job], size: int) -> list[Job]:
    """``jobs`` with the training jobs of each configuration (every field but the seed
    alike) grouped ``size`` seeds to a job, in the order their first seed came; every
    other job as it was. ``size`` 1: the jobs unchanged."""
    jobs = list(jobs)
    if size <= 1:
        return jobs
    groups: dict[tuple, list[TrainJob]] = {}
    out: list[Job | tuple] = []
    for job in jobs:
        if not isinstance(job, TrainJob):
            out.append(job)
            continue
        key = tuple((k, v) for k, v in asdict(job).items() if k != "seed")
        group = groups.setdefault(key, [])
        if len(group) % size == 0:
            out.append((key, len(group) // size))  # where this batch goes
        group.append(job)
    batched: list[Job] = []
    for item in out:
        if isinstance(item, tuple):
            key, index = item
            members = tuple(groups[key][index * size : (index + 1) * size])
            batched.append(members[0] if len(members) == 1 else SeedBatchJob(members))
        else:
            batched.append(item)
    return batched


def condition_settings(scenario: str, condition: str, sensing: str = "kalman") -> EnvSettings:
    """The scenario settings a condition name stands for."""
    return EnvSettings(scenario=scenario, condition=condition, sensing=sensing)


@dataclass(frozen=True)
class JobResult:
    job: Job
    ok: bool
    skipped: bool
    seconds: float
    message: str = ""


def training_grid(
    scenarios: Iterable[str],
    methods: Iterable[str],
    variants: Iterable[str],
    seeds: Iterable[int],
    profile: str,
) -> list[TrainJob]:
    """Every (scenario, method, variant, seed) training job ('' = the full method)."""
    p = PROFILES[profile]
    return [
        TrainJob(s, m, v, seed, p.train_episodes, p.eval_episodes, profile)
        for s in scenarios
        for m in methods
        for v in variants
        for seed in seeds
    ]


# the variants a reference is evaluated in (every one of them is a row of the tables)
REFERENCE_VARIANTS: dict[str, tuple[str, ...]] = {
    "constant": CONSTANT_VARIANTS,
    "privileged": ("", "no-hidden-channel"),
}


def reference_grid(
    scenarios: Iterable[str], methods: Iterable[str], episodes: int
) -> list[EvalJob]:
    return [
        EvalJob(s, m, c, episodes, v)
        for s in scenarios
        for m in methods
        for v in REFERENCE_VARIANTS.get(m, ("",))
        for c in REFERENCE_CONDITIONS
    ]


def reproduce_grid(profile: str, reference_episodes: int | None = None) -> list[Job]:
    """What ``rampbench reproduce`` runs for a profile: the reference evaluations, then
    every learning method (PER-HRL first) and PER-HRL's paper ablations on both
    scenarios, and the profile's extra PER-HRL variants on their seeds, seed by seed
    (so a grid stopped part-way has whole tables for its first seeds), then every
    trained run evaluated under each named traffic condition.
    A condition job starts once its run has ended (:class:`Schedule`)."""
    from rampbench.agents import available_methods
    from rampbench.scenarios import SCENARIOS
    from rampbench.variants import PAPER_ABLATIONS

    p = PROFILES[profile]
    methods = available_methods()
    learners = [m for m, cls in methods.items() if cls.trainable]
    references = [m for m, cls in methods.items() if not cls.trainable]
    n_reference = p.eval_episodes if reference_episodes is None else reference_episodes
    jobs: list[Job] = list(reference_grid(SCENARIOS, references, n_reference))
    learners.sort(key=lambda m: (m != "per-hrl", m))
    configurations = [(m, "") for m in learners] + [("per-hrl", v) for v in PAPER_ABLATIONS]
    extras = [("per-hrl", v) for v in p.extra_variants]
    trained = []
    for seed in sorted(set(p.seeds) | set(p.extra_seeds)):
        chosen = (configurations if seed in p.seeds else []) + (
            extras if seed in p.extra_seeds else [])  # fmt: skip
        for method, variant in chosen:
            for scenario in SCENARIOS:
                trained.append(TrainJob(scenario, method, variant, seed, p.train_episodes,
                                        p.eval_episodes, profile))  # fmt: skip
    jobs += trained
    return jobs + condition_grid(trained, profile)


def condition_grid(trained: Iterable[TrainJob], profile: str) -> list[ConditionJob]:
    """Every trained run evaluated under each named condition (the profile's episodes;
    none when it has none)."""
    episodes = PROFILES[profile].condition_episodes
    return [
        ConditionJob(j.scenario, j.method, j.variant, j.seed, c, episodes)
        for j in trained
        for c in run_conditions(profile)
    ]


def run_conditions(profile: str) -> list[str]:
    """The named conditions each trained run of ``profile`` is evaluated under: every
    one but the mixture (its own evaluation), when the profile has condition episodes."""
    known = PROFILES.get(profile)
    return list(REFERENCE_CONDITIONS[1:]) if known and known.condition_episodes else []


class Schedule:
    """The order a grid's jobs start in. A condition job waits while the grid still has
    the training job that makes its run (a run not in the grid: it starts at once, and
    fails if the run is unfinished); a waiting condition job whose run has ended starts
    before any other job, so that a grid stopped part-way leaves its finished runs
    whole; every other job starts in the order given."""

    def __init__(self, jobs: Iterable[Job], root: Path) -> None:
        self.queue = list(jobs)
        self.root = root
        self.training: set[Path] = {
            folder for job in self.queue if isinstance(job, TrainJob | SeedBatchJob)
            for folder in _result_folders(job, root)
        }  # fmt: skip

    def _waits(self, job: Job) -> bool:
        return isinstance(job, ConditionJob) and job.run_folder(self.root) in self.training

    def next(self) -> Job | None:
        """The next job to start (taken off the queue), or None while every queued job
        waits for a training job that has not ended (or the queue is empty)."""
        ready = [j for j in self.queue if not self._waits(j)]
        if not ready:
            return None
        first = next((j for j in ready if isinstance(j, ConditionJob)), ready[0])
        self.queue.remove(first)
        return first

    def ended(self, job: Job) -> None:
        """``job`` ended (finished or failed): the condition jobs of its runs may start."""
        if isinstance(job, TrainJob | SeedBatchJob):
            self.training -= set(_result_folders(job, self.root))


def expected_runs(profile: str) -> int:
    """How many training runs the profile's reproduce grid holds."""
    return sum(isinstance(j, TrainJob) for j in reproduce_grid(profile))


def run_job(job: Job, root: str) -> JobResult:
    """Run one job in this process (the pool's unit of work)."""
    base = Path(root)
    t0 = time.perf_counter()
    if job.complete(base):
        return JobResult(job, True, True, 0.0)
    try:
        if isinstance(job, TrainJob | SeedBatchJob):
            from rampbench.runs import complete_runs

            # a training job is a batch of one: the single-seed path
            members = job.members if isinstance(job, SeedBatchJob) else (job,)
            first = members[0]
            prof = PROFILES[first.profile]
            env_settings = EnvSettings(scenario=first.scenario, condition=first.condition,
                                       density=first.density, obstacle=first.obstacle)  # fmt: skip
            every, episodes = first.validate_every, first.validate_episodes
            results = complete_runs(
                first.method, env_settings, [j.folder(base) for j in members],
                [j.seed for j in members], eval_episodes=first.eval_episodes,
                evaluate_after=first.evaluate, episodes=first.episodes,
                variant=first.variant or None, profile=first.profile, resume=first.resume,
                checkpoint_every=first.checkpoint_every,
                validate_every=prof.validate_every if every is None else every,
                validate_episodes=prof.validate_episodes if episodes is None else episodes,
                method_config=dict(prof.method_config) or None,
                tensorboard=Path(first.tensorboard) if first.tensorboard else None,
            )  # fmt: skip
            stopped = [r for r in results if isinstance(r, Exception)]
            if len(stopped) == 1:
                raise stopped[0]
            if stopped:
                raise RuntimeError("; ".join(str(r) for r in stopped))
        elif isinstance(job, ConditionJob):
            from rampbench.runs import evaluate_run

            run = job.run_folder(base)
            if not (run / "DONE").exists():
                raise FileNotFoundError(f"{run} is not a finished run")
            sensing = json.loads((run / "config.json").read_text())["env_settings"]["sensing"]
            env_settings = condition_settings(job.scenario, job.condition, sensing)
            # no traces: the report draws the run's own evaluation traces, and a
            # condition is complete with its summary
            evaluate_run(run, job.episodes, out_dir=job.folder(base),
                         env_overrides=env_settings.model_dump(), traces=0)  # fmt: skip
        else:
            from rampbench.agents import get_method
            from rampbench.evaluation import evaluate, make_env, start_evaluation
            from rampbench.files import write_json

            folder = job.folder(base)
            start_evaluation(folder)  # an unfinished evaluation restarts
            env_settings = condition_settings(job.scenario, job.condition)
            from rampbench.runs import kept_traces

            traces = 0 if job.variant else kept_traces(job.scenario, job.method,
                                                        condition=job.condition)  # fmt: skip
            settings = EvalSettings(method=job.method, env=env_settings, episodes=job.episodes,
                                    traces=traces)  # fmt: skip
            cls = get_method(job.method)
            env = make_env(env_settings, cls.action_mode)
            config = method_overrides(job.variant, cls.default_config()) or None
            agent = cls(env.observation_space, env.action_space, config=config,
                        seed=EVAL_SEED_START)  # fmt: skip
            t_eval = time.perf_counter()
            # a variant's row is a floor or the ceiling's twin in the conditions table:
            # its outcomes, observed and lane-wide ΔV, without the counterfactual copies
            # (three times its cost)
            extra = {"counterfactual_dv": False} if job.variant else None
            _, result = evaluate(agent, settings, out_dir=folder, variant=job.variant,
                                 env_extra=extra)  # fmt: skip
            result["wall_time_s"] = round(time.perf_counter() - t_eval, 1)
            write_json(folder / "eval_summary.json", result)
        return JobResult(job, True, False, time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - one failing job must not stop the grid
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        return JobResult(job, False, False, time.perf_counter() - t0, detail)


def run_local(
    jobs: list[Job],
    root: Path,
    workers: int = 2,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run jobs on a local pool of ``workers`` processes; results in completion order."""
    results: list[JobResult] = []
    pending = [j for j in jobs if not j.complete(root)]
    for j in jobs:
        if j not in pending:
            r = JobResult(j, True, True, 0.0)
            results.append(r)
            if on_result:
                on_result(r)
    if not pending:
        return results
    schedule = Schedule(pending, root)

    def record(r: JobResult) -> None:
        schedule.ended(r.job)
        results.append(r)
        if on_result:
            on_result(r)

    if workers <= 1:
        while (job := schedule.next()) is not None:
            record(run_job(job, str(root)))
        return results
    spawn, me = get_context("spawn"), os.getpid()
    with ProcessPoolExecutor(max_workers=workers, mp_context=spawn, initializer=die_with_parent,
                             initargs=(me,)) as pool:  # fmt: skip
        running: dict[Future, Job] = {}
        while True:
            # one job per worker in flight, so that the next is chosen when a worker frees
            while len(running) < workers and (job := schedule.next()) is not None:
                running[pool.submit(run_job, job, str(root))] = job
            if not running:
                return results
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                job = running.pop(fut)
                try:
                    r = fut.result()
                except Exception as exc:  # noqa: BLE001 - a crashed worker is one failed job
                    r = JobResult(job, False, False, 0.0, f"worker died: {exc}")
                record(r)


def die_with_parent(parent: int) -> None:
    """A pool worker's first act: end when the process that started it ends. A worker
    outlives a killed parent otherwise, and goes on training its job's run folders while
    a resumed grid trains them again: two writers of one run. Linux's parent-death
    signal (SIGTERM; every write is atomic and a run resumes from its checkpoint);
    elsewhere nothing."""
    if sys.platform != "linux":
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent ended before the signal was armed
        os._exit(1)


def describe(job: Job) -> dict:
    return {"kind": type(job).__name__, **asdict(job)}


# -- Ray backend --------------------------------------------------------------------------
RAY_HINT = "the Ray backend needs Ray: pip install 'rampbench[ray]'"


def _pack(root: Path, folders: list[Path], skip: tuple[str, ...] = ()) -> bytes:
    """Folders under ``root`` as tar.gz bytes, named relative to it (``skip``: file names
    to leave out)."""
    import io
    import tarfile

    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for folder in folders:
            if not folder.exists():
                continue
            for path in sorted(folder.rglob("*")):
                if path.is_file() and path.name not in skip and not path.name.endswith(".tmp"):
                    tar.add(path, arcname=path.relative_to(root).as_posix())
    return buf.getvalue()


def _unpack(data: bytes, root: Path) -> None:
    import io
    import tarfile

    root.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(root, filter="data")


def _result_folders(job: Job, root: Path) -> list[Path]:
    """The folders a job writes: a seed batch's, one per seed."""
    if isinstance(job, SeedBatchJob):
        return [m.folder(root) for m in job.members]
    return [job.folder(root)]


def _state_folders(job: Job, root: Path) -> list[Path]:
    """What a job needs to start from: its own folders, or the run it evaluates."""
    return [job.run_folder(root)] if isinstance(job, ConditionJob) else _result_folders(job, root)


def ray_task(job: Job, state: bytes) -> tuple[JobResult, bytes]:
    """One job on a Ray worker: in a scratch root seeded with the job's folders' state
    (so an unfinished run resumes), returning its finished folders (no checkpoint)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="rampbench-") as scratch:
        root = Path(scratch)
        if state:
            _unpack(state, root)
        result = run_job(job, str(root))
        if not result.ok:
            raise RuntimeError(f"{job.label()}: {result.message}")  # Ray retries, then reports
        return result, _pack(root, _result_folders(job, root), skip=("checkpoint.pt",))


def run_ray(
    jobs: list[Job],
    root: Path,
    address: str | None = None,
    max_retries: int = 2,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run jobs as Ray tasks (a local Ray, or the cluster at ``address``) and collect
    their folders into ``root``; failed tasks are retried ``max_retries`` times, then
    reported. Results in completion order."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(RAY_HINT) from exc
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(ray_task)
    results: list[JobResult] = []
    pending = []
    for job in jobs:
        if job.complete(root):
            r = JobResult(job, True, True, 0.0)
            results.append(r)
            if on_result:
                on_result(r)
        else:
            pending.append(job)
    schedule = Schedule(pending, root)
    # as many tasks in flight as the cluster has CPUs: the next is chosen when one frees
    # (a condition job of a finished run before another training job)
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    refs: dict = {}
    while True:
        while len(refs) < slots and (start := schedule.next()) is not None:
            skip = ("checkpoint.pt",) if isinstance(start, ConditionJob) else ()
            refs[task.remote(start, _pack(root, _state_folders(start, root), skip=skip))] = start
        if not refs:
            return results
        ready, _ = ray.wait(list(refs), num_returns=1)
        job = refs.pop(ready[0])
        try:
            result, folders = ray.get(ready[0])
            _unpack(folders, root)
        except Exception as exc:  # noqa: BLE001 - reported, never dropped
            message = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            result = JobResult(job, False, False, 0.0, message)
        schedule.ended(job)
        results.append(result)
        if on_result:
            on_result(result)
