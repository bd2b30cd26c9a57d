"""The job grid: what a grid runs, and how one job runs.

Four kinds of job:

* :class:`TrainJob` trains a learning method into its run folder and evaluates it;
* :class:`SeedBatchJob` trains several seeds of one configuration together;
* :class:`ConditionJob` evaluates a finished run under a named traffic condition;
* :class:`EvalJob` evaluates a method that does not learn (the references) under one
  traffic condition into ``results/reference/<scenario>/<method>/<cond>``.

A job whose folder is complete is skipped, an unfinished one resumed; a failing job is
reported and the others go on. :mod:`rampbench.backends` runs them, on a local pool or
Ray.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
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


def seed_batches(
    jobs: Iterable[Job], size: int, per_method: Mapping[str, int] | None = None
) -> list[Job]:
    """``jobs`` with the training jobs of each configuration (every field but the seed
    alike) grouped ``size`` seeds to a job (a method in ``per_method``: its own size
    there), in the order their first seed came; every other job as it was. Size 1: the
    jobs unchanged."""
    sizes = per_method or {}
    groups: dict[tuple, list[TrainJob]] = {}
    out: list[Job | tuple] = []
    for job in jobs:
        if not isinstance(job, TrainJob):
            out.append(job)
            continue
        key = tuple((k, v) for k, v in asdict(job).items() if k != "seed")
        group = groups.setdefault(key, [])
        n = max(1, sizes.get(job.method, size))
        if len(group) % n == 0:
            out.append((key, n, len(group) // n))  # where this batch goes
        group.append(job)
    batched: list[Job] = []
    for item in out:
        if isinstance(item, tuple):
            key, n, index = item
            members = tuple(groups[key][index * n : (index + 1) * n])
            batched.append(members[0] if len(members) == 1 else SeedBatchJob(members))
        else:
            batched.append(item)
    return batched


REFERENCES = "references"  # what select_jobs calls the reference evaluations


def configuration_of(job: TrainJob | ConditionJob) -> str:
    """The configuration a run belongs to, as ``rampbench status`` names it
    (``per-hrl``, ``per-hrl+no-gat``)."""
    return f"{job.method}+{job.variant}" if job.variant else job.method


def select_jobs(
    jobs: Iterable[Job], configurations: Iterable[str] | None = None,
    seeds: Iterable[int] | None = None,
) -> list[Job]:  # fmt: skip
    """The part of a grid (``seed_batches`` already applied) that makes the runs of
    ``configurations`` (None: every one; :data:`REFERENCES` names the reference
    evaluations) and ``seeds`` (None: every one): their training jobs and condition
    evaluations, in the grid's order (the references only when named, or with neither
    argument given: they have no seed). A seed batch runs whole when it makes a named
    seed, since a run depends on the batch it was trained in; the condition jobs of
    each of its runs come with it."""
    jobs = list(jobs)
    names = None if configurations is None else set(configurations)
    wanted = None if seeds is None else set(seeds)

    def named(job: TrainJob | ConditionJob) -> bool:
        return (names is None or configuration_of(job) in names) and (
            wanted is None or job.seed in wanted)  # fmt: skip

    made: set[tuple[str, str, int]] = set()  # (scenario, configuration, seed) of kept runs
    kept: set[Job] = set()
    for job in jobs:
        if isinstance(job, EvalJob):  # no seed: kept when named, or with the whole grid
            if REFERENCES in (names or ()) or (names is None and wanted is None):
                kept.add(job)
        elif isinstance(job, TrainJob | SeedBatchJob):
            members = job.members if isinstance(job, SeedBatchJob) else (job,)
            if any(named(m) for m in members):
                kept.add(job)
                made |= {(m.scenario, configuration_of(m), m.seed) for m in members}
    return [
        j
        for j in jobs
        if j in kept
        or (isinstance(j, ConditionJob) and (j.scenario, configuration_of(j), j.seed) in made)
    ]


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
    A condition job starts once its run has ended (``backends.Schedule``)."""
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
            from rampbench.evaluation import evaluate, finish_evaluation, make_env, start_evaluation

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
            finish_evaluation(folder, result)
        return JobResult(job, True, False, time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - one failing job must not stop the grid
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        return JobResult(job, False, False, time.perf_counter() - t0, detail)


@dataclass(frozen=True)
class Progress:
    """How far one configuration (scenario, method, variant) of a grid has come."""

    scenario: str
    name: str  # method[+variant]
    seeds: int  # runs the grid holds
    trained: int  # runs trained, selected and evaluated on the mixture
    whole: int  # trained runs with every named-condition evaluation too
    conditions: int  # named-condition evaluations done
    condition_jobs: int  # named-condition evaluations the grid holds
    episodes: int  # training episodes its unfinished runs have played so far
    whole_folders: tuple[Path, ...]


def grid_progress(jobs: Iterable[Job], root: Path) -> tuple[list[Progress], list[Path], int]:
    """Per configuration of a grid (its seeds unbatched), how many runs are trained and
    whole; the folders of the finished reference evaluations and how many the grid
    holds."""
    from rampbench.files import read_csv_rows

    jobs = list(jobs)
    conditions: dict[Path, list[ConditionJob]] = {}
    for job in jobs:
        if isinstance(job, ConditionJob):
            conditions.setdefault(job.run_folder(root), []).append(job)
    per_config: dict[tuple[str, str], list[TrainJob]] = {}
    for job in jobs:
        if isinstance(job, TrainJob):
            name = f"{job.method}+{job.variant}" if job.variant else job.method
            per_config.setdefault((job.scenario, name), []).append(job)
    rows = []
    for (scenario, name), members in per_config.items():
        trained, whole, done, total, episodes = 0, [], 0, 0, 0
        for job in members:
            folder = job.folder(root)
            evaluations = conditions.get(folder, [])
            evaluated = sum(c.complete(root) for c in evaluations)
            done, total = done + evaluated, total + len(evaluations)
            if job.complete(root):
                trained += 1
                if evaluated == len(evaluations):
                    whole.append(folder)
            else:
                episodes += len(read_csv_rows(folder / "train_episodes.csv"))
        rows.append(Progress(scenario, name, len(members), trained, len(whole), done, total,
                             episodes, tuple(whole)))  # fmt: skip
    references = [j for j in jobs if isinstance(j, EvalJob)]
    finished = [j.folder(root) for j in references if j.complete(root)]
    return rows, finished, len(references)
