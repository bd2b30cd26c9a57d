"""The ``rampbench`` command line: thin — it parses, validates and calls the library.

Errors (unknown names, bad numbers, unreadable files) print one line to stderr and
exit with code 2; nothing existing is overwritten.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table
from typer.core import TyperGroup

from rampbench.files import jsonable, write_json, write_text

try:  # typer 0.2x carries its own click
    from typer._click.exceptions import NoArgsIsHelpError, UsageError
except ImportError:  # earlier typer runs on click
    from click.exceptions import NoArgsIsHelpError, UsageError  # type: ignore[assignment]

err = Console(stderr=True)
out = Console()


class OneLineErrors(TyperGroup):
    """Usage errors (a bad number, an unknown option, a missing one) as one line and
    exit code 2, like every other error here — not typer's boxed usage text."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except NoArgsIsHelpError as exc:
            exc.show()  # no arguments: the help, as asked for by no_args_is_help
            sys.exit(0)
        except UsageError as exc:
            err.print(f"[bold red]error:[/] {exc.format_message()}", highlight=False,
                      soft_wrap=True, markup=True)  # fmt: skip
            sys.exit(2)
        except typer.Abort:
            err.print("interrupted")
            sys.exit(130)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=OneLineErrors,
    add_completion=False,
    no_args_is_help=True,
    help="Evaluation and ablation toolkit for RL lane-change policies at highway ramps.",
)


def fail(message: str) -> NoReturn:
    err.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


def _validation_message(exc: ValidationError) -> str:
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"])
    msg = first["msg"].removeprefix("Value error, ")
    return f"{where}: {msg}" if where else msg


def _progress(label: str, total: int, enabled: bool) -> Progress:
    return Progress(
        TextColumn(f"[bold]{label}[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("success {task.fields[success]:5.1f} %"),
        TimeRemainingColumn(),
        console=err,
        disable=not enabled,
        transient=False,
    )


def _evaluate_with_progress(agent, settings, label: str, out_dir: Path | None, variant: str = ""):
    """Greedy evaluation with a progress bar (episodes, success so far, ETA) on stderr."""
    from rampbench.evaluation import evaluate as run_evaluation

    successes = 0
    with _progress(label, settings.episodes, err.is_terminal) as bar:
        task = bar.add_task("eval", total=settings.episodes, success=0.0)

        def hook(done: int, row: dict) -> None:
            nonlocal successes
            successes += row["outcome"] == "success"
            bar.update(task, completed=done, success=100.0 * successes / done)

        return run_evaluation(agent, settings, out_dir=out_dir, progress=hook, variant=variant)


# The condition of an evaluation or a rendering; None: the run's own (or the default)
DensityOption = Annotated[
    str | None, typer.Option(help="low, medium or high [default: medium, or the run's]")
]
ObstacleOption = Annotated[
    bool | None,
    typer.Option("--obstacle/--no-obstacle", help="stationary vehicle [default: the run's]"),
]
SensingOption = Annotated[
    str | None, typer.Option(help="kalman, raw or onboard [default: kalman, or the run's]")
]


def _condition(**given: Any) -> dict[str, Any]:
    """The condition options that were given."""
    return {key: value for key, value in given.items() if value is not None}


@app.command("list")
def list_cmd(
    what: Annotated[
        str, typer.Argument(help="methods, scenarios, variants, profiles, or all")
    ] = "all",
) -> None:
    """List methods, scenarios, sensing modes and densities, and profiles."""
    from rampbench.agents import available_methods
    from rampbench.config import PROFILES
    from rampbench.scenarios import DENSITIES, ENV_IDS
    from rampbench.sensing import MODES

    sections = ("methods", "scenarios", "variants", "profiles")
    if what != "all" and what not in sections:
        fail(f"unknown list {what!r}; choose from {', '.join(sections)}, all")
    if what in ("all", "methods"):
        t = Table(title="methods", title_justify="left")
        t.add_column("name")
        t.add_column("action mode")
        t.add_column("description")
        for name, cls in available_methods().items():
            t.add_row(name, cls.action_mode, cls.description)
        out.print(t)
    if what in ("all", "scenarios"):
        t = Table(title="scenarios", title_justify="left")
        t.add_column("name")
        t.add_column("gymnasium id")
        for name, env_id in ENV_IDS.items():
            t.add_row(name, env_id)
        out.print(t)
    if what in ("all", "variants"):
        t = Table(title="scenario variants", title_justify="left")
        t.add_column("option")
        t.add_column("values")
        t.add_row("--density", ", ".join(f"{k} ({v:g} veh/km/lane)" for k, v in DENSITIES.items()))
        t.add_row("--sensing", ", ".join(MODES))
        t.add_row("--obstacle", "a stationary vehicle in the target lane in the merge zone")
        out.print(t)
        from rampbench.variants import PAPER_ABLATIONS, VARIANTS

        t = Table(title="method variants (--variant, ablate)", title_justify="left")
        t.add_column("name")
        t.add_column("description")
        for name, spec in VARIANTS.items():
            paper = " [paper ablation]" if name in PAPER_ABLATIONS else ""
            t.add_row(name, spec["description"] + paper)
        out.print(t)
    if what in ("all", "profiles"):
        t = Table(title="profiles", title_justify="left")
        for col in ("name", "train episodes", "eval episodes", "seeds", "description"):
            t.add_column(col)
        for p in PROFILES.values():
            seeds = ",".join(map(str, p.seeds))
            t.add_row(p.name, str(p.train_episodes), str(p.eval_episodes), seeds, p.description)
        out.print(t)


@app.command()
def evaluate(
    run: Annotated[
        Path | None, typer.Option(help="a trained run folder: evaluate its policy.pt")
    ] = None,
    method: Annotated[str, typer.Option(help="method name (rampbench list methods)")] = "",
    scenario: Annotated[str, typer.Option(help="cut-in or cut-out")] = "",
    variant: Annotated[
        str, typer.Option(help="a variant of --method (rampbench list variants)")
    ] = "",
    episodes: Annotated[int, typer.Option(help="evaluation episodes")] = 200,
    seed: Annotated[int, typer.Option(help="first evaluation seed")] = 10_000,
    density: DensityOption = None,
    obstacle: ObstacleOption = None,
    sensing: SensingOption = None,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="write eval_episodes.csv, summary and traces here (with --run: leaves the run"
            " folder untouched; without: into the run folder, if it has no evaluation yet)",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
) -> None:
    """Greedy evaluation of a method (or of a trained run) on held-out seeds."""
    from rampbench.agents import get_method
    from rampbench.config import EnvSettings, EvalSettings
    from rampbench.variants import method_overrides, resolve

    condition = _condition(density=density, obstacle=obstacle, sensing=sensing)
    if run is not None:
        if variant:
            fail("--variant goes with --method; a run folder has its own variant")
        _evaluate_run(run, episodes, seed, as_json, out_dir, condition)
        return
    if not method or not scenario:
        fail("give --run DIR, or --method and --scenario")
    try:
        cls = get_method(method)
        spec = resolve(variant)
        config = method_overrides(variant, cls.default_config())
        env = EnvSettings(scenario=scenario, **condition)
        settings = EvalSettings(
            method=method,
            env=env.model_copy(update=spec["env"]),  # a variant's sensing wins, as in training
            episodes=episodes,
            seed=seed,
            traces=3,
        )
    except ValidationError as exc:
        fail(_validation_message(exc))
    except KeyError as exc:
        fail(str(exc.args[0]))
    from rampbench.evaluation import make_env

    probe = make_env(settings.env, cls.action_mode)
    try:
        agent = cls(probe.observation_space, probe.action_space, config=config or None, seed=seed)
    except ValueError as exc:  # a variant of another method's switches
        fail(f"variant {variant!r} does not apply to {method}: {exc}")
    if out_dir is not None:
        from rampbench.evaluation import EvaluationExistsError, start_evaluation

        try:
            start_evaluation(out_dir)
        except EvaluationExistsError as exc:
            fail(str(exc))
        except OSError as exc:
            fail(f"cannot create {out_dir}: {exc.strerror}")
    name = f"{method}+{variant}" if variant else method
    try:
        _, result = _evaluate_with_progress(
            agent, settings, f"{name} on {scenario}", out_dir, variant
        )
    except OSError as exc:
        fail(f"cannot write in {out_dir}: {exc.strerror or exc}")
    if out_dir is not None:
        write_json(out_dir / "eval_summary.json", result)
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result)) + "\n")
    else:
        _print_summary(result)


@app.command()
def render(
    out: Annotated[Path, typer.Option("--out", help="the video to write: FILE.gif or FILE.mp4")],
    run: Annotated[Path | None, typer.Option(help="a trained run folder: its policy.pt")] = None,
    method: Annotated[str, typer.Option(help="method name (rampbench list methods)")] = "",
    scenario: Annotated[str, typer.Option(help="cut-in or cut-out (with --method)")] = "",
    variant: Annotated[str, typer.Option(help="a variant of --method")] = "",
    seed: Annotated[int, typer.Option(help="the episode's seed")] = 10_000,
    density: DensityOption = None,
    obstacle: ObstacleOption = None,
    decisions: Annotated[
        int | None, typer.Option(help="stop after this many decisions (default: the episode)")
    ] = None,
    every: Annotated[int, typer.Option(help="keep every n-th simulation frame")] = 1,
) -> None:
    """Watch a policy drive one greedy episode: a GIF or MP4 of highway-env's frames with
    the safety field, the attention, the decision, the waypoint and the outcome drawn on."""
    from rampbench.agents import get_method
    from rampbench.config import EnvSettings
    from rampbench.render import VIDEO_FORMATS, render_episode, render_run
    from rampbench.variants import method_overrides, resolve

    condition = _condition(density=density, obstacle=obstacle)
    if every < 1 or (decisions is not None and decisions < 1):
        fail("--every and --decisions must be at least 1")
    if out.suffix.lower() not in VIDEO_FORMATS:
        fail(f"--out {out}: give a {' or '.join(VIDEO_FORMATS)} file")
    try:
        if run is not None:
            result = render_run(run, out, seed, condition, max_decisions=decisions, every=every)
        elif method and scenario:
            cls = get_method(method)
            spec = resolve(variant)
            env = EnvSettings(scenario=scenario, **condition).model_copy(update=spec["env"])
            from rampbench.evaluation import make_env

            probe = make_env(env, cls.action_mode)
            agent = cls(probe.observation_space, probe.action_space,
                        config=method_overrides(variant, cls.default_config()) or None,
                        seed=seed)  # fmt: skip
            result = render_episode(agent, scenario, seed, out, env.env_config(agent.action_mode),
                                    max_decisions=decisions, every=every)  # fmt: skip
        else:
            fail("give --run DIR, or --method and --scenario")
    except ValidationError as exc:
        fail(_validation_message(exc))
    except KeyError as exc:
        fail(str(exc.args[0]))
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        fail(f"cannot render: {exc}")
    err.print(f"{out}: {result['frames']} frames, {result['decisions']} decisions,"
              f" {result['outcome']}")  # fmt: skip


@app.command()
def report(
    root: Annotated[
        Path, typer.Option("--root", "--runs", help="results root holding reference/ and runs/")
    ] = Path("results/paper"),
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="where the tables go (default: the root)")
    ] = None,
    formats: Annotated[
        str, typer.Option("--format", help="comma-separated: md,csv,tex")
    ] = "md,csv,tex",
    readme: Annotated[
        Path | None,
        typer.Option(help="a Markdown file whose headline block gets headline.md (README.md)"),
    ] = None,
    videos: Annotated[
        bool, typer.Option(help="also render an evaluation episode of each seed-0 PER-HRL run")
    ] = False,
) -> None:
    """Tables and figures recomputed from the episode rows of the evaluation and run
    folders under the root (nothing else is read)."""
    from rampbench.report import write_report
    from rampbench.report.tables import splice_headline

    wanted = {f.strip() for f in formats.split(",") if f.strip()}
    unknown = wanted - {"md", "csv", "tex"}
    if unknown or not wanted:
        fail(f"unknown format {', '.join(sorted(unknown)) or '(none)'}; choose from md, csv, tex")
    if not root.is_dir():
        fail(f"{root} is not a folder")
    try:
        written = write_report(root, root if out_dir is None else out_dir, wanted, videos)
    except (FileNotFoundError, ValueError, KeyError, json.JSONDecodeError) as exc:
        fail(str(exc))
    for path in written:
        err.print(f"wrote {path}")
    if readme is not None:
        headline = [p for p in written if p.name == "headline.md"]
        if not headline:
            fail("--readme needs the md format (headline.md)")
        try:
            document = readme.read_text(encoding="utf-8")
            text = splice_headline(document, headline[0].read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:  # UnicodeDecodeError is a ValueError
            fail(f"{readme}: {exc}")
        write_text(readme, text, event="report_file")
        err.print(f"wrote the headline into {readme}")


@app.command()
def diagnose(
    run: Annotated[Path, typer.Option(help="a trained run folder")],
    episodes: Annotated[int, typer.Option(help="greedy episodes to play")] = 20,
    seed: Annotated[
        int | None, typer.Option(help="first seed (default: the diagnostic seed range)")
    ] = None,
    policy: Annotated[
        str, typer.Option(help="selected (policy.pt) or last (the end of training)")
    ] = "selected",
    as_json: Annotated[bool, typer.Option("--json", help="print the result as JSON")] = False,
) -> None:
    """Value calibration: the run's learned values for its greedy actions against the
    discounted returns that followed (bias, and divergence outside the returns' range);
    and where its collisions happen and what gaps its lane changes start into."""
    from rampbench.diagnostics import value_calibration

    if not run.is_dir():
        fail(f"{run} is not a folder")
    try:
        result = value_calibration(
            run, episodes=episodes, policy=policy, **({} if seed is None else {"seed": seed})
        )
    except (FileNotFoundError, KeyError, ValueError, json.JSONDecodeError) as exc:
        fail(f"cannot diagnose {run}: {exc}")
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result)) + "\n")
        return
    name = result["method"] + (f"+{result['variant']}" if result["variant"] else "")
    name += "" if policy == "selected" else f" ({policy} policy)"
    t = Table(title=f"{name} on {result['scenario']}: {result['decisions']} greedy decisions,"
                    f" {result['episodes']} episodes from seed {result['seed']},"
                    f" γ = {result['gamma']}")  # fmt: skip
    for col in ("level", "decisions", "mean Q", "mean G", "bias Q-G", "mean |Q-G|", "Q range",
                "G range", "Q / G at start"):  # fmt: skip
        t.add_column(col, no_wrap=True)
    for level, r in result["levels"].items():
        t.add_row(
            level, str(r["decisions"]), f"{r['mean_value']:.2f}", f"{r['mean_return']:.2f}",
            f"{r['mean_error']:+.2f}",
            f"{r['mean_abs_error']:.2f}", "{:.2f} … {:.2f}".format(*r["value_range"]),
            "{:.2f} … {:.2f}".format(*r["return_range"]),
            f"{r['first_value']:.2f} / {r['first_return']:.2f}",
        )  # fmt: skip
    wide = Console(width=max(out.width, 130))  # nine columns: never squeezed into "…"
    wide.print(t)
    wide.print("Q: the method's value for its greedy action; G: the discounted return that"
              " followed. outcomes: "
              + ", ".join(f"{k} {v}" for k, v in sorted(result["outcomes"].items())))  # fmt: skip
    if result["actor"] is not None:
        a = result["actor"]
        pinned = " — PINNED at a bound (a saturated actor)" if a["pinned"] else ""
        wide.print(f"actor output, greedy: {a['min']:+.3f} … {a['max']:+.3f}{pinned}")
    lc = result["lane_changes"]

    def metres(v: float | None) -> str:
        return "–" if v is None else f"{v:.1f} m"

    wide.print(
        f"lane changes: {lc['starts']} started, {lc['first_decision']} in an episode's first"
        f" decision ({lc['first_decision_collided']} of those episodes ended in a collision);"
        f" {lc['short_gap']} into a gap under {lc['short_gap_m']:g} m (leader or"
        f" follower in the target lane, true, bumper to bumper), {lc['short_gap_collided']}"
        f" of those episodes ended in a collision; {lc['unsafe']} unsafe by eq. 7 v3's rule"
        " (a short gap or a short closing TTC, config['reward']); median gap at the start: leader"
        f" {metres(lc['median_lead_gap'])}, follower {metres(lc['median_lag_gap'])}."
        " collisions: " + (", ".join(f"{k} {v}" for k, v in lc["collisions"].items()) or "none")
    )


def _evaluate_run(
    run: Path, episodes: int, seed: int, as_json: bool, out_dir: Path | None = None,
    overrides: dict | None = None,
) -> None:  # fmt: skip
    from rampbench.evaluation import EvaluationExistsError
    from rampbench.runs import evaluate_run

    if not run.is_dir():
        fail(f"{run} is not a folder")
    if out_dir is None and (run / "eval_summary.json").exists():
        fail(f"{run} is evaluated already; give --out to evaluate it again elsewhere")
    try:
        config = json.loads((run / "config.json").read_text(encoding="utf-8"))
        variant = config.get("variant")
        label = f"{config.get('method')}{f'+{variant}' if variant else ''}"
        with _progress(f"{label} on {config.get('scenario')}", episodes, err.is_terminal) as bar:
            task = bar.add_task("eval", total=episodes, success=0.0)
            successes = 0

            def hook(done: int, row: dict) -> None:
                nonlocal successes
                successes += row["outcome"] == "success"
                bar.update(task, completed=done, success=100.0 * successes / done)

            result = evaluate_run(run, episodes, seed, out_dir=out_dir, env_overrides=overrides,
                                  progress=hook)  # fmt: skip
    except EvaluationExistsError as exc:
        fail(str(exc))
    except ValidationError as exc:
        fail(_validation_message(exc))
    except (OSError, KeyError, ValueError, TypeError, AttributeError) as exc:
        fail(f"cannot evaluate run {run}: {exc}")
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result)) + "\n")
    else:
        _print_summary(result)


@app.command()
def train(
    method: Annotated[str, typer.Option(help="a learning method (rampbench list methods)")],
    scenario: Annotated[str, typer.Option(help="cut-in or cut-out")],
    variant: Annotated[str, typer.Option(help="ablation variant (rampbench list)")] = "",
    seeds: Annotated[str, typer.Option(help="comma-separated run seeds")] = "0",
    episodes: Annotated[
        int | None, typer.Option(help="training episodes (default: the profile's)")
    ] = None,
    profile: Annotated[str, typer.Option(help="smoke, quick, tune or paper")] = "paper",
    density: Annotated[str, typer.Option(help="low, medium or high")] = "medium",
    obstacle: Annotated[bool, typer.Option("--obstacle")] = False,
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
    address: Annotated[str | None, typer.Option(help="Ray cluster address")] = None,
) -> None:
    """Train and evaluate a method; one run folder per seed under --out, resumable. With
    --workers > 1 or --backend ray the seeds run as jobs of the grid."""
    from rampbench.agents import get_method
    from rampbench.config import PROFILES, EnvSettings
    from rampbench.runs import complete_run
    from rampbench.training import TrainingError, run_dir
    from rampbench.variants import resolve

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    prof = PROFILES[profile]
    out_dir = Path("results") / profile / "runs" if out_dir is None else out_dir
    seed_list = _seeds(seeds)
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
        env_settings = EnvSettings(scenario=scenario, density=density, obstacle=obstacle)
    except KeyError as exc:
        fail(str(exc.args[0]))
    except ValidationError as exc:
        fail(_validation_message(exc))
    if not cls.trainable:
        fail(f"method {method!r} does not learn; use rampbench evaluate")
    if workers > 1 or backend != "local":
        from rampbench.jobs import TrainJob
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
                density=density,
                obstacle=obstacle,
                checkpoint_every=checkpoint_every,
                validate_every=n_validate,
                validate_episodes=n_validation_episodes,
                evaluate=evaluate_after,
                resume=resume,
                tensorboard=None if tensorboard is None else str(tensorboard),
            )
            for seed in seed_list
        ]
        results = _run_grid(jobs, out_dir.parent, workers, backend, address)
        if any(not r.ok for r in results):
            raise typer.Exit(code=1)
        return
    for seed in seed_list:
        folder = run_dir(out_dir, scenario, method, variant or None, seed)
        label = f"{folder.parent.name} seed {seed} on {scenario}"
        recent: list[float] = []
        with Progress(
            TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(),
            TextColumn("success(100) {task.fields[success]:5.1f} %  ε {task.fields[eps]:.2f}"),
            TimeRemainingColumn(), console=err, disable=not err.is_terminal,
        ) as bar:  # fmt: skip
            task = bar.add_task("train", total=n_episodes, success=0.0, eps=1.0)

            def hook(done: int, total: int, row: dict, recent=recent, task=task, bar=bar) -> None:
                recent.append(float(row["outcome"] == "success"))
                del recent[:-100]
                bar.update(task, completed=done, success=100 * sum(recent) / len(recent),
                           eps=float(row.get("epsilon", 0.0)))  # fmt: skip

            try:
                result = complete_run(
                    method, env_settings, folder, eval_episodes=prof.eval_episodes,
                    evaluate_after=evaluate_after, train_progress=hook, seed=seed,
                    episodes=n_episodes, variant=variant or None, profile=profile,
                    resume=resume, checkpoint_every=checkpoint_every,
                    validate_every=n_validate, validate_episodes=n_validation_episodes,
                    method_config=dict(prof.method_config) or None, tensorboard=tensorboard,
                )  # fmt: skip
            except TrainingError as exc:
                fail(str(exc))
            except OSError as exc:  # the disk filled up, or the folder is not writable
                fail(f"cannot write in {folder}: {exc.strerror or exc}; the last checkpoint"
                     " stays, --resume continues the run")  # fmt: skip
        err.print(f"{'evaluated' if result else 'trained'} {folder}")
        if result:
            _print_summary(result)


def _run_grid(
    jobs: list, root: Path, workers: int, backend: str = "local", address: str | None = None
) -> list:
    """Run jobs on the local pool or Ray, with one line per finished job."""
    from rampbench.jobs import RAY_HINT, run_local, run_ray

    if workers < 1:
        fail("--workers must be at least 1")
    if backend not in ("local", "ray"):
        fail(f"unknown backend {backend!r}; choose from local, ray")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            fail(RAY_HINT)
    done = 0
    with Progress(
        TextColumn("[bold]grid[/]"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
        console=err, disable=not err.is_terminal,
    ) as bar:  # fmt: skip
        task = bar.add_task("grid", total=len(jobs))

        def on_result(r) -> None:
            nonlocal done
            done += 1
            bar.update(task, completed=done)
            state = "skipped (complete)" if r.skipped else ("ok" if r.ok else "FAILED")
            err.print(f"{r.job.label()}: {state} {r.seconds:.0f} s {r.message}", highlight=False)

        if backend == "ray":
            results = run_ray(jobs, root, address=address, on_result=on_result)
        else:
            results = run_local(jobs, root, workers=workers, on_result=on_result)
    failed = [r for r in results if not r.ok]
    if failed:
        err.print(f"[bold red]{len(failed)} of {len(results)} jobs failed[/]")
    return results


def _scenarios(text: str) -> list[str]:
    """One scenario, or every one for 'all'."""
    from rampbench.scenarios import SCENARIOS

    if text == "all":
        return list(SCENARIOS)
    if text not in SCENARIOS:
        fail(f"unknown scenario {text!r}; choose from {', '.join(SCENARIOS)}, all")
    return [text]


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        fail(f"--seeds must be comma-separated integers, got {text!r}")
    if not seeds or any(s < 0 for s in seeds):
        fail("--seeds needs at least one non-negative integer")
    return seeds


@app.command()
def ablate(
    scenario: Annotated[str, typer.Option(help="cut-in, cut-out or all")] = "all",
    variants: Annotated[str, typer.Option(help="comma-separated, or 'paper' / 'all'")] = "paper",
    method: Annotated[str, typer.Option(help="the method to ablate")] = "per-hrl",
    seeds: Annotated[str, typer.Option(help="comma-separated run seeds (default: profile's)")] = "",
    profile: Annotated[str, typer.Option(help="smoke, quick, tune or paper")] = "paper",
    workers: Annotated[int, typer.Option(help="local worker processes")] = 2,
    backend: Annotated[str, typer.Option(help="local or ray")] = "local",
    address: Annotated[str | None, typer.Option(help="Ray cluster address")] = None,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="results root (default: results/<profile>)")
    ] = None,
) -> None:
    """Train and evaluate the full method and its ablation variants."""
    from rampbench.config import PROFILES
    from rampbench.jobs import training_grid
    from rampbench.variants import PAPER_ABLATIONS, VARIANTS

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    names = {"paper": list(PAPER_ABLATIONS), "all": list(VARIANTS)}.get(
        variants, [v.strip() for v in variants.split(",") if v.strip()]
    )
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        fail(f"unknown variant {unknown[0]!r}; choose from {', '.join(VARIANTS)}")
    scenarios = _scenarios(scenario)
    seed_list = _seeds(seeds) if seeds else list(PROFILES[profile].seeds)
    jobs = training_grid(scenarios, [method], ["", *names], seed_list, profile)
    _run_grid(jobs, Path("results") / profile if out_dir is None else out_dir, workers,
              backend, address)  # fmt: skip


@app.command()
def tune(
    methods: Annotated[str, typer.Option(help="comma-separated learning methods or all")] = "all",
    scenario: Annotated[str, typer.Option(help="cut-in, cut-out or all")] = "all",
    profile: Annotated[str, typer.Option(help="the sweep's budget")] = "tune",
    workers: Annotated[int, typer.Option(help="local worker processes")] = 2,
    backend: Annotated[str, typer.Option(help="local or ray")] = "local",
    address: Annotated[str | None, typer.Option(help="Ray cluster address")] = None,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="results root (default: results/<profile>)")
    ] = None,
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
    scenarios = _scenarios(scenario)
    root = Path("results") / profile if out_dir is None else out_dir
    results = _run_grid(tuning_grid(names, scenarios, profile), root, workers, backend, address)
    if any(r.ok for r in results):
        report(root=root, out_dir=root, formats="md,csv,tex")
        err.print(f"sweep table: {root / 'tuning.md'}")


@app.command()
def reproduce(
    profile: Annotated[str, typer.Option(help="smoke, quick, tune or paper")] = "paper",
    workers: Annotated[int, typer.Option(help="local worker processes")] = 2,
    backend: Annotated[str, typer.Option(help="local or ray")] = "local",
    address: Annotated[str | None, typer.Option(help="Ray cluster address")] = None,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="results root (default: results/<profile>)")
    ] = None,
    reference_episodes: Annotated[
        int | None, typer.Option(help="episodes per reference run (default: the profile's)")
    ] = None,
) -> None:
    """Everything: reference evaluations, every learning method and the paper's
    ablations on both scenarios over the profile's seeds, then the report."""
    import time as _time

    from rampbench.config import PROFILES
    from rampbench.jobs import phases, reproduce_grid

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    from rampbench.evaluation import git_commit

    start = _time.perf_counter()
    started = _time.strftime("%Y-%m-%dT%H:%M:%SZ", _time.gmtime())
    out_dir = Path("results") / profile if out_dir is None else out_dir  # profiles never mix
    results = []
    for part in phases(reproduce_grid(profile, reference_episodes)):
        results += _run_grid(part, out_dir, workers, backend, address)
    report(root=out_dir, out_dir=out_dir, formats="md,csv,tex")
    wall = _time.perf_counter() - start
    # every invocation on this root, so that a grid resumed over several sessions still
    # adds up to its measured wall time
    log = out_dir / "reproduce.json"
    history = json.loads(log.read_text(encoding="utf-8")) if log.exists() else []
    history.append({
        "profile": profile, "started": started, "wall_time_s": round(wall, 1),
        "workers": workers, "backend": backend, "git_commit": git_commit(),
        "jobs": len(results), "ran": sum(r.ok and not r.skipped for r in results),
        "skipped": sum(r.skipped for r in results), "failed": sum(not r.ok for r in results),
    })  # fmt: skip
    write_json(log, history)
    err.print(f"rampbench reproduce ({profile}): {wall:.0f} s wall time (logged in {log})")


def _print_summary(s: dict) -> None:
    t = Table(title=f"{s['method']} on {s['scenario']} ({s['episodes']} episodes)")
    t.add_column("metric")
    t.add_column("value", justify="right")
    lo, hi = s["success_rate_ci95"]
    t.add_row("success %", f"{s['success_rate']:.1f}  [{lo:.1f}, {hi:.1f}]")
    for key in ("collision_rate", "timeout_rate", "off_road_rate"):
        t.add_row(key.replace("_rate", " %"), f"{s[key]:.1f}")
    for key in (
        "speed_impact_kmh", "mean_speed_kmh", "lane_changes_per_episode", "time_to_goal_s",
        "min_ttc_s", "max_abs_jerk",
    ):  # fmt: skip
        t.add_row(key, f"{s[key]:.2f}")
    out.print(t)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        err.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()
