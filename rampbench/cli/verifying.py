"""Commands that check and trim what a results root keeps: ``verify`` and ``slim``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rampbench.cli.app import app, err, fail, out


@app.command()
def verify(
    runs: Annotated[
        list[Path],
        typer.Option(
            "--run",
            metavar="<path>",
            help="a trained run folder (repeat for several; the seeds of "
            "one batch share one retraining)",
        ),
    ],
    scratch: Annotated[
        Path | None, typer.Option(help="where the retraining goes (default: a temporary folder)")
    ] = None,
    restore_weights: Annotated[
        bool,
        typer.Option(
            "--restore-weights",
            help="write the retrained policy.pt into a run whose weights were left out, "
            "when every file checks",
        ),
    ] = False,
) -> None:
    """Retrain runs (with the seeds of their batch, as config.json records them) and
    compare every training row, the validations, the selection and the weights' sha256
    with what each run holds; exit code 1 when any differs. It costs what training the
    batches costs, once per batch."""
    from rampbench.verification import NOTES, verify_runs

    for run in runs:
        if not (run / "config.json").exists() or not (run / "selection.json").exists():
            fail(f"{run} is not a trained run folder (config.json, selection.json)")
    results = verify_runs(runs, scratch, restore_weights)
    for run, checks in results.items():
        if len(results) > 1:
            out.print(f"{run}:")
        for check in checks:
            if check.name == "code":  # which code trained it: said, not judged
                said = "the same" if check.same else "another commit"
                out.print(f"code: {said} ({check.detail})")
            elif check.name in NOTES:
                out.print(f"{check.name}: {check.detail}")
            else:
                out.print(f"{check.name}: {'same' if check.same else 'DIFFERS'} ({check.detail})")
    if not all(c.same for checks in results.values() for c in checks if c.name not in NOTES):
        raise typer.Exit(1)


def weights_left_out(keep_seeds: int, budget_mb: float | None) -> str:
    """What :func:`rampbench.verification.slim_root` left out, in words."""
    past = f" or past {budget_mb:g} MB a configuration" if budget_mb is not None else ""
    return f"the weights of seed {keep_seeds} and above{past} left out"


@app.command()
def slim(
    root: Annotated[Path, typer.Option("--root", help="results root holding runs/")],
    keep_seeds: Annotated[
        int | None,
        typer.Option(
            min=0, help="the seeds below this keep their weights [default: the paper grid's]"
        ),  # fmt: skip
    ] = None,
    weights_budget_mb: Annotated[
        float | None,
        typer.Option(
            min=0,
            help="the most one configuration's kept weights take on a scenario; seeds "
            "past it keep their sha256 (seed 0 keeps its weights) [default: the paper grid's]",
        ),
    ] = None,
) -> None:
    """Leave out the weights and evaluation traces of the finished runs of seed
    KEEP_SEEDS and above, and of the seeds whose weights would take a configuration past
    WEIGHTS_BUDGET_MB (their sha256 stays in selection.json; ``rampbench verify --run``
    checks a retraining against it), delete every finished run's resume state and
    unselected weights, and keep every finished run's and reference's rows
    xz-compressed. A run with evaluations still to make is left as it is."""
    from rampbench.config import PROFILES
    from rampbench.verification import slim_root

    if not (root / "runs").is_dir():
        fail(f"{root} holds no runs/ folder")
    paper = PROFILES["paper"]  # a slim by hand keeps what the grid's own keeps
    keep_seeds = (paper.weights_seeds or 0) if keep_seeds is None else keep_seeds
    if weights_budget_mb is None:
        weights_budget_mb = paper.weights_budget_mb
    slimmed, kept = slim_root(root, keep_seeds, weights_budget_mb)
    for run, why in kept:
        err.print(f"kept the weights of {run}: {why}")
    err.print(
        f"slimmed {len(slimmed)} finished runs: rows compressed, resume state deleted, "
        f"{weights_left_out(keep_seeds, weights_budget_mb)}"
    )
