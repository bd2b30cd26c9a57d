"""The command line's shared pieces: the app and its one-line errors, the consoles,
progress bars, the condition options, seeds and scenarios, the job grid's runner and
the summary table."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table
from typer.core import TyperGroup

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


def validation_message(exc: ValidationError) -> str:
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"])
    msg = first["msg"].removeprefix("Value error, ")
    return f"{where}: {msg}" if where else msg


def progress_bar(label: str, total: int, enabled: bool) -> Progress:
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


def evaluate_with_progress(agent, settings, label: str, out_dir: Path | None, variant: str = ""):
    """Greedy evaluation with a progress bar (episodes, success so far, ETA) on stderr."""
    from rampbench.evaluation import evaluate as run_evaluation

    successes = 0
    with progress_bar(label, settings.episodes, err.is_terminal) as bar:
        task = bar.add_task("eval", total=settings.episodes, success=0.0)

        def hook(done: int, row: dict) -> None:
            nonlocal successes
            successes += row["outcome"] == "success"
            bar.update(task, completed=done, success=100.0 * successes / done)

        return run_evaluation(agent, settings, out_dir=out_dir, progress=hook, variant=variant)


# The job grid's options (ablate, tune, reproduce)
WorkersOption = Annotated[int, typer.Option(help="local worker processes")]
SeedBatchOption = Annotated[
    int | None, typer.Option(help="seeds of one configuration trained together in one process "
                             "(1: one at a time) [default: the profile's]", min=1),
]  # fmt: skip
BackendOption = Annotated[str, typer.Option(help="local or ray")]
AddressOption = Annotated[str | None, typer.Option(help="Ray cluster address")]
RootOption = Annotated[
    Path | None, typer.Option("--out", help="results root (default: results/<profile>)")
]

# The condition of an evaluation or a rendering; None: the run's own (or the default)
DensityOption = Annotated[
    str | None, typer.Option(help="low, medium or high [default: medium, or the run's]")
]
ObstacleOption = Annotated[
    bool | None,
    typer.Option("--obstacle/--no-obstacle", help="stationary vehicle [default: the run's]"),
]
ConditionOption = Annotated[
    str | None,
    typer.Option(
        help="a traffic condition, or mixture (rampbench list conditions) [default: the run's;"
        " mixture with --method, unless --density or --obstacle is given]"
    ),
]
SensingOption = Annotated[
    str | None, typer.Option(help="kalman, raw or onboard [default: kalman, or the run's]")
]


def condition_options(**given: Any) -> dict[str, Any]:
    """The condition options that were given."""
    return {key: value for key, value in given.items() if value is not None}


def run_grid(
    jobs: list,
    root: Path,
    workers: int,
    backend: str = "local",
    address: str | None = None,
    also: Callable[[Any], None] | None = None,
) -> list:
    """Run jobs on the local pool or Ray, with one line per finished job (and ``also``
    called with each job's result)."""
    from rampbench.backends import RAY_HINT, run_local, run_ray

    if workers < 1:
        fail("--workers must be at least 1")
    if backend not in ("local", "ray"):
        fail(f"unknown backend {backend!r}; choose from local, ray")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            fail(RAY_HINT)
    done = skipped = 0

    def report_skipped() -> None:
        # complete jobs are counted, not listed: a resumed grid skips hundreds
        nonlocal skipped
        if skipped:
            err.print(f"{skipped} jobs already complete: skipped", highlight=False)
            skipped = 0

    with Progress(
        TextColumn("[bold]grid[/]"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
        console=err, disable=not err.is_terminal,
    ) as bar:  # fmt: skip
        task = bar.add_task("grid", total=len(jobs))

        def on_result(r) -> None:
            nonlocal done, skipped
            done += 1
            bar.update(task, completed=done)
            if r.skipped:
                skipped += 1
            else:
                report_skipped()
                state = "ok" if r.ok else "FAILED"
                # one line per job, however narrow the log's console
                err.print(f"{r.job.label()}: {state} {r.seconds:.0f} s {r.message}",
                          highlight=False, soft_wrap=True)  # fmt: skip
            if also is not None:
                also(r)

        if backend == "ray":
            results = run_ray(jobs, root, address=address, on_result=on_result)
        else:
            results = run_local(jobs, root, workers=workers, on_result=on_result)
        report_skipped()
    failed = [r for r in results if not r.ok]
    if failed:
        err.print(f"[bold red]{len(failed)} of {len(results)} jobs failed[/]")
    return results


def parse_scenarios(text: str) -> list[str]:
    """One scenario, or every one for 'all'."""
    from rampbench.scenarios import SCENARIOS

    if text == "all":
        return list(SCENARIOS)
    if text not in SCENARIOS:
        fail(f"unknown scenario {text!r}; choose from {', '.join(SCENARIOS)}, all")
    return [text]


def parse_seeds(text: str) -> list[int]:
    """Run seeds: comma-separated integers and ranges, ``0-9`` or ``0,2,5-7``."""
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            lo, sep, hi = part.partition("-")
            seeds += list(range(int(lo), int(hi) + 1)) if sep else [int(part)]
    except ValueError:
        fail(f"--seeds must be comma-separated integers or ranges (0-9), got {text!r}")
    if not seeds or any(s < 0 for s in seeds):
        fail("--seeds needs at least one non-negative integer")
    if len(set(seeds)) != len(seeds):
        fail(f"--seeds names a seed twice: {text!r}")
    return seeds


def print_summary(s: dict) -> None:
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
