"""Commands that check and trim what a results root keeps: ``verify`` and ``slim``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rampbench.cli.app import app, err, fail, out


@app.command()
def verify(
    run: Annotated[Path, typer.Option("--run", help="a trained run folder")],
    scratch: Annotated[
        Path | None, typer.Option(help="where the retraining goes (default: a temporary folder)")
    ] = None,
) -> None:
    """Retrain a run (with the seeds of its batch, as its config.json records them) and
    compare every training row, the validations, the selection and the weights' sha256
    with what the run holds; exit code 1 when any differs. It costs what training the
    batch costs."""
    from rampbench.verification import verify_run

    if not (run / "config.json").exists() or not (run / "selection.json").exists():
        fail(f"{run} is not a trained run folder (config.json, selection.json)")
    checks = verify_run(run, scratch)
    for check in checks:
        if check.name == "code":  # which code trained it: said, not judged
            out.print(f"code: {'the same' if check.same else 'another commit'} ({check.detail})")
            continue
        out.print(f"{check.name}: {'same' if check.same else 'DIFFERS'} ({check.detail})")
    if not all(c.same for c in checks if c.name != "code"):
        raise typer.Exit(1)


@app.command()
def slim(
    root: Annotated[Path, typer.Option("--root", help="results root holding runs/")],
    keep_seeds: Annotated[
        int | None,
        typer.Option(
            min=0, help="the seeds below this keep their weights [default: the paper grid's]"
        ),  # fmt: skip
    ] = None,
) -> None:
    """Leave out the weights of the finished runs of seed KEEP_SEEDS and above (their
    sha256 stays in selection.json; ``rampbench verify --run`` checks a retraining
    against it), delete every finished run's resume state (checkpoint.pt) and keep
    every finished run's and reference's rows xz-compressed. A run with evaluations
    still to make is left as it is."""
    from rampbench.verification import slim_root

    if not (root / "runs").is_dir():
        fail(f"{root} holds no runs/ folder")
    if keep_seeds is None:  # a slim by hand keeps what the grid's own keeps
        from rampbench.config import PROFILES

        keep_seeds = PROFILES["paper"].weights_seeds or 0
    slimmed, kept = slim_root(root, keep_seeds)
    for run, why in kept:
        err.print(f"kept the weights of {run}: {why}")
    err.print(f"slimmed {len(slimmed)} finished runs: rows compressed, resume state deleted, "
              f"the weights of seed {keep_seeds} and above left out")  # fmt: skip
