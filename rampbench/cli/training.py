"""Commands that train: ``train``, ``ablate``, ``tune``, ``reproduce``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from rampbench.cli.app import (
    AddressOption,
    BackendOption,
    ConditionOption,
    DensityOption,
    ObstacleOption,
    RootOption,
    SeedBatchOption,
    WorkersOption,
    app,
    condition_options,
    err,
    fail,
    parse_scenarios,
    parse_seeds,
    print_summary,
    run_grid,
    validation_message,
)
from rampbench.cli.reporting import report
from rampbench.files import write_json


@app.command()
def train(
    method: Annotated[str, typer.Option(help="a learning method (rampbench list methods)")],
    scenario: Annotated[str, typer.Option(help="cut-in or cut-out")],
    variant: Annotated[str, typer.Option(help="ablation variant (rampbench list)")] = "",
    seeds: Annotated[str, typer.Option(help="run seeds: comma-separated, ranges (0-9)")] = "0",
    seed_batch: SeedBatchOption = None,
    episodes: Annotated[
        int | None, typer.Option(help="training episodes (default: the profile's)")
    ] = None,
    profile: Annotated[str, typer.Option(help="smoke, quick, tune or paper")] = "paper",
    condition: ConditionOption = None,
    density: DensityOption = None,
    obstacle: ObstacleOption = None,
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="root of the run folders (default: results/<profile>/runs)"),
    ] = None,
    resume: Annotated[bool, typer.Option("--resume", help="continue unfinished runs")] = False,
    checkpoint_every: Annotated[int, typer.Option(help="episodes between checkpoints")] = 50,
    validate_every: Annotated[
        int | None,
        typer.Option(help="episodes between greedy validations, 0: none (default: profile's)"),
    ] = None,
    validate_episodes: Annotated[
        int | None, typer.Option(help="episodes per validation (default: the profile's)")
    ] = None,
    evaluate_after: Annotated[
        bool, typer.Option("--evaluate/--no-evaluate", help="greedy evaluation when done")
    ] = True,
    tensorboard: Annotated[
        Path | None,
        typer.Option(help="also write the training curves as TensorBoard event files here"),
    ] = None,
    workers: Annotated[int, typer.Option(help=">1: seeds in parallel on the job grid")] = 1,
    backend: Annotated[str, typer.Option(help="local or ray (job grid)")] = "local",
    address: AddressOption = None,
) -> None:
    """Train and evaluate a method; one run folder per seed under --out, resumable. With
    --workers > 1 or --backend ray the seeds run as jobs of the grid."""
    from rampbench.agents import get_method
    from rampbench.config import PROFILES, EnvSettings
    from rampbench.runs import complete_runs
    from rampbench.training import TrainingError, run_dir
    from rampbench.variants import resolve

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    prof = PROFILES[profile]
    seed_batch = prof.seed_batch_of(method) if seed_batch is None else seed_batch
    out_dir = Path("results") / profile / "runs" if out_dir is None else out_dir
    seed_list = parse_seeds(seeds)
    n_episodes = prof.train_episodes if episodes is None else episodes
    if n_episodes < 1 or checkpoint_every < 1:
        fail("--episodes and --checkpoint-every must be at least 1")
    n_validate = prof.validate_every if validate_every is None else validate_every
    n_validation_episodes = (
        prof.validate_episodes if validate_episodes is None else validate_episodes
    )
    if n_validate < 0 or (n_validate and n_validation_episodes < 1):
        fail("--validate-every must be >= 0, and --validate-episodes >= 1 when validating")
    try:
        cls = get_method(method)
        resolve(variant)
        overrides = condition_options(condition=condition, density=density, obstacle=obstacle)
        env_settings = EnvSettings(scenario=scenario, **overrides)
    except KeyError as exc:
        fail(str(exc.args[0]))
    except ValidationError as exc:
        fail(validation_message(exc))
    if not cls.trainable:
        fail(f"method {method!r} does not learn; use rampbench evaluate")
    if workers > 1 or backend != "local":
        from rampbench.jobs import TrainJob, seed_batches
        from rampbench.training import unfinished

        # --out is the root of the run folders here too, and every option of the
        # single-process path means the same in a job
        if not resume:
            for seed in seed_list:
                folder = run_dir(out_dir, scenario, method, variant or None, seed)
                if unfinished(folder):
                    fail(f"{folder} holds an unfinished run; pass --resume to continue it")
        jobs = [
            TrainJob(
                scenario,
                method,
                variant,
                seed,
                n_episodes,
                prof.eval_episodes,
                profile,
                runs=out_dir.name,
                condition=env_settings.condition,
                density=env_settings.density,
                obstacle=env_settings.obstacle,
                checkpoint_every=checkpoint_every,
                validate_every=n_validate,
                validate_episodes=n_validation_episodes,
                evaluate=evaluate_after,
                resume=resume,
                tensorboard=None if tensorboard is None else str(tensorboard),
            )
            for seed in seed_list
        ]
        results = run_grid(seed_batches(jobs, seed_batch), out_dir.parent, workers, backend,
                           address)  # fmt: skip
        if any(not r.ok for r in results):
            raise typer.Exit(code=1)
        return
    for first in range(0, len(seed_list), seed_batch):
        batch = seed_list[first : first + seed_batch]
        folders = [run_dir(out_dir, scenario, method, variant or None, s) for s in batch]
        with Progress(
            TextColumn("[bold]{task.description}[/]"), BarColumn(), MofNCompleteColumn(),
            TextColumn("success(100) {task.fields[success]:5.1f} %  ε {task.fields[eps]:.2f}"),
            TimeRemainingColumn(), console=err, disable=not err.is_terminal,
        ) as bar:  # fmt: skip
            tasks = [
                bar.add_task(f"{f.parent.name} seed {s} on {scenario}", total=n_episodes,
                             success=0.0, eps=1.0)
                for f, s in zip(folders, batch, strict=True)
            ]  # fmt: skip
            recent: list[list[float]] = [[] for _ in batch]

            def hook(k: int, done: int, total: int, row: dict, bar=bar, tasks=tasks,
                     recent=recent) -> None:  # fmt: skip
                recent[k].append(float(row["outcome"] == "success"))
                del recent[k][:-100]
                bar.update(tasks[k], completed=done,
                           success=100 * sum(recent[k]) / len(recent[k]),
                           eps=float(row.get("epsilon", 0.0)))  # fmt: skip

            try:
                results = complete_runs(
                    method, env_settings, folders, batch, eval_episodes=prof.eval_episodes,
                    evaluate_after=evaluate_after, train_progress=hook,
                    episodes=n_episodes, variant=variant or None, profile=profile,
                    resume=resume, checkpoint_every=checkpoint_every,
                    validate_every=n_validate, validate_episodes=n_validation_episodes,
                    method_config=dict(prof.method_config) or None, tensorboard=tensorboard,
                )  # fmt: skip
            except TrainingError as exc:
                fail(str(exc))
            except OSError as exc:  # the disk filled up, or the folder is not writable
                fail(f"cannot write in {out_dir}: {exc.strerror or exc}; the last checkpoints"
                     " stay, --resume continues the runs")  # fmt: skip
        stopped = [r for r in results if isinstance(r, TrainingError)]
        for folder, result in zip(folders, results, strict=True):
            if isinstance(result, TrainingError):
                continue
            err.print(f"{'evaluated' if result else 'trained'} {folder}")
            if result:
                print_summary(result)
        if stopped:
            fail(str(stopped[0]))


@app.command()
def ablate(
    scenario: Annotated[str, typer.Option(help="cut-in, cut-out or all")] = "all",
    variants: Annotated[str, typer.Option(help="comma-separated, or 'paper' / 'all'")] = "paper",
    method: Annotated[str, typer.Option(help="the method to ablate")] = "per-hrl",
    seeds: Annotated[
        str, typer.Option(help="run seeds: comma-separated, ranges (default: the profile's)")
    ] = "",
    profile: Annotated[str, typer.Option(help="smoke, quick, tune or paper")] = "paper",
    workers: WorkersOption = 2,
    backend: BackendOption = "local",
    address: AddressOption = None,
    out_dir: RootOption = None,
    reference_episodes: Annotated[
        int,
        typer.Option(
            help="also evaluate the references on both scenarios, under the mixture "
            "and each condition, this many episodes each (0: none)",
            min=0,
        ),
    ] = 0,
    seed_batch: SeedBatchOption = None,
) -> None:
    """Train and evaluate the full method and its ablation variants (on the training
    mixture, then under each named condition); with --reference-episodes, also the
    references the tables compare them with."""
    from rampbench.agents import available_methods
    from rampbench.config import PROFILES
    from rampbench.jobs import condition_grid, reference_grid, seed_batches, training_grid
    from rampbench.scenarios import SCENARIOS
    from rampbench.variants import PAPER_ABLATIONS, VARIANTS

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    names = {"paper": list(PAPER_ABLATIONS), "all": list(VARIANTS)}.get(
        variants, [v.strip() for v in variants.split(",") if v.strip()]
    )
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        fail(f"unknown variant {unknown[0]!r}; choose from {', '.join(VARIANTS)}")
    scenarios = parse_scenarios(scenario)
    seed_list = parse_seeds(seeds) if seeds else list(PROFILES[profile].seeds)
    seed_batch = PROFILES[profile].seed_batch_of(method) if seed_batch is None else seed_batch
    trained = training_grid(scenarios, [method], ["", *names], seed_list, profile)
    root = Path("results") / profile if out_dir is None else out_dir
    references = [m for m, cls in available_methods().items() if not cls.trainable]
    checks = reference_grid(SCENARIOS, references, reference_episodes) if reference_episodes else []
    # the runs (the longest jobs first), the references, and each run under every named
    # condition once it has finished (backends.Schedule)
    jobs = [*seed_batches(trained, seed_batch), *checks, *condition_grid(trained, profile)]
    run_grid(jobs, root, workers, backend, address)


@app.command()
def tune(
    methods: Annotated[str, typer.Option(help="comma-separated learning methods or all")] = "all",
    scenario: Annotated[str, typer.Option(help="cut-in, cut-out or all")] = "all",
    profile: Annotated[str, typer.Option(help="the sweep's budget")] = "tune",
    workers: WorkersOption = 2,
    backend: BackendOption = "local",
    address: AddressOption = None,
    out_dir: RootOption = None,
) -> None:
    """The same-budget learning-rate sweep: every method's learning rates x0.5, x1, x2 on
    each scenario, then the report with tuning.md (criterion: late validation success)."""
    from rampbench.agents import available_methods
    from rampbench.config import PROFILES
    from rampbench.tuning import tuning_grid

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    learners = [m for m, cls in available_methods().items() if cls.trainable]
    names = learners if methods == "all" else [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in names if m not in learners]
    if unknown or not names:
        fail(f"unknown learning method {unknown[0] if unknown else methods!r}; "
             f"choose from {', '.join(learners)}, all")  # fmt: skip
    scenarios = parse_scenarios(scenario)
    root = Path("results") / profile if out_dir is None else out_dir
    results = run_grid(tuning_grid(names, scenarios, profile), root, workers, backend, address)
    if any(r.ok for r in results):
        report(root=root, out_dir=root, formats="md,csv,tex")
        err.print(f"sweep table: {root / 'tuning.md'}")


@app.command()
def reproduce(
    profile: Annotated[str, typer.Option(help="smoke, quick, tune or paper")] = "paper",
    workers: WorkersOption = 2,
    backend: BackendOption = "local",
    address: AddressOption = None,
    out_dir: RootOption = None,
    reference_episodes: Annotated[
        int | None, typer.Option(help="episodes per reference run (default: the profile's)")
    ] = None,
    seed_batch: SeedBatchOption = None,
    only: Annotated[
        str | None,
        typer.Option(
            help="comma-separated configurations to run, as `rampbench status` "
            "names them (robust-hrl, per-hrl+no-gat), or references; "
            "default: the whole grid"
        ),
    ] = None,
    seeds: Annotated[
        str | None,
        typer.Option(
            help="the runs' seeds to run (2,3 or 0-4; a seed batch runs whole "
            "when it makes one of them); default: the profile's"
        ),
    ] = None,
) -> None:
    """Everything: reference evaluations, every learning method and the paper's
    ablations on both scenarios over the profile's seeds (and its extra variants), then
    the report; runs of the seeds past the profile's ``weights_seeds`` (or its
    ``weights_budget_mb``) keep their weights' digest instead of the weights. ``--only``
    / ``--seeds`` run a part of that grid (the same jobs, batches and folders), for a
    session that has time for it."""
    import time as _time

    from rampbench.config import PROFILES
    from rampbench.jobs import (
        REFERENCES,
        TrainJob,
        configuration_of,
        reproduce_grid,
        seed_batches,
        select_jobs,
    )

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    from rampbench.evaluation import git_commit

    start = _time.perf_counter()
    started = _time.strftime("%Y-%m-%dT%H:%M:%SZ", _time.gmtime())
    out_dir = Path("results") / profile if out_dir is None else out_dir  # profiles never mix
    seed_batch, per_method = PROFILES[profile].seed_batch_sizes(seed_batch)
    grid = reproduce_grid(profile, reference_episodes)
    jobs = seed_batches(grid, seed_batch, per_method)
    configurations = None if only is None else [c.strip() for c in only.split(",") if c.strip()]
    if configurations is not None:
        known = {configuration_of(j) for j in grid if isinstance(j, TrainJob)} | {REFERENCES}
        unknown = [c for c in configurations if c not in known]
        if unknown or not configurations:
            fail(f"unknown configuration {unknown[0] if unknown else only!r}; choose from "
                 f"{', '.join(sorted(known))}")  # fmt: skip
    seed_list = None if seeds is None else parse_seeds(seeds)
    if configurations is not None or seed_list is not None:
        jobs = select_jobs(jobs, configurations, seed_list)
    # every invocation on this root, so that a grid resumed over several sessions still
    # adds up to its measured wall time; rewritten after each job, so that an invocation
    # stopped part-way (a session's end) counts up to its last finished job
    log = out_dir / "reproduce.json"
    history = json.loads(log.read_text(encoding="utf-8")) if log.exists() else []
    entry: dict[str, Any] = {
        "profile": profile, "started": started, "wall_time_s": 0.0, "workers": workers,
        "backend": backend, "git_commit": git_commit(), "seed_batch": seed_batch,
        "method_seed_batch": per_method, "jobs": len(jobs), "ran": 0, "skipped": 0,
        "failed": 0, "finished": False,
    }  # fmt: skip
    if configurations is not None or seed_list is not None:  # a part of the grid
        entry.update(only=configurations, seeds=seed_list)
    history.append(entry)

    def count(r) -> None:
        entry["wall_time_s"] = round(_time.perf_counter() - start, 1)
        entry["skipped" if r.skipped else "ran" if r.ok else "failed"] += 1
        write_json(log, history)

    results = run_grid(jobs, out_dir, workers, backend, address, also=count)
    report(root=out_dir, out_dir=out_dir, formats="md,csv,tex")
    keep = PROFILES[profile].weights_seeds
    if keep is not None:  # the other seeds keep their weights' sha256 (rampbench verify)
        from rampbench.cli.verifying import weights_left_out
        from rampbench.verification import slim_root

        budget = PROFILES[profile].weights_budget_mb
        slimmed, _ = slim_root(out_dir, keep, budget)
        err.print(f"slimmed {len(slimmed)} finished runs: rows compressed, resume state "
                  f"deleted, {weights_left_out(keep, budget)}")  # fmt: skip
    wall = _time.perf_counter() - start
    entry.update(wall_time_s=round(wall, 1), finished=True, jobs=len(results))
    write_json(log, history)
    err.print(f"rampbench reproduce ({profile}): {wall:.0f} s wall time (logged in {log})")
