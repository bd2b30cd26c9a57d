"""Commands that read: ``list``, ``status`` and ``report``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from rampbench.cli.app import (
    app,
    err,
    fail,
    out,
)
from rampbench.files import write_text


@app.command("list")
def list_cmd(
    what: Annotated[
        str, typer.Argument(help="methods, scenarios, conditions, variants, profiles, or all")
    ] = "all",
    as_json: Annotated[
        bool, typer.Option("--json", help="conditions only: print them as JSON")
    ] = False,
) -> None:
    """List methods, scenarios, traffic conditions, sensing modes and densities, and
    profiles."""
    from rampbench.agents import available_methods
    from rampbench.config import PROFILES
    from rampbench.scenarios import DENSITIES, ENV_IDS
    from rampbench.scenarios.conditions import listing
    from rampbench.sensing import MODES

    sections = ("methods", "scenarios", "conditions", "variants", "profiles")
    if what != "all" and what not in sections:
        fail(f"unknown list {what!r}; choose from {', '.join(sections)}, all")
    if as_json:
        if what != "conditions":
            fail("--json goes with: rampbench list conditions")
        sys.stdout.write(json.dumps(listing()) + "\n")
        return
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
    if what in ("all", "conditions"):
        t = Table(title="traffic conditions (--condition)", title_justify="left")
        for col in ("name", "critical", "description"):
            t.add_column(col)
        for row in listing():
            t.add_row(row["name"], "yes" if row["critical"] else "", row["description"])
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
def status(
    profile: Annotated[str, typer.Option(help="the grid: smoke, quick, tune or paper")] = "paper",
    root: Annotated[
        Path | None, typer.Option("--root", help="its results root [default: results/<profile>]")
    ] = None,
    finished: Annotated[
        bool,
        typer.Option(
            "--finished",
            help="print only the folders of whole runs and finished reference evaluations",
        ),
    ] = False,
) -> None:
    """How far ``rampbench reproduce --profile P`` has come under its root: per
    configuration, runs trained and whole (every named condition evaluated too), and
    the training episodes its unfinished runs have played (a resume continues from
    their last checkpoint)."""
    from rampbench.config import PROFILES
    from rampbench.jobs import grid_progress, reproduce_grid

    if profile not in PROFILES:
        fail(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    base = Path("results") / profile if root is None else root
    rows, references, reference_jobs = grid_progress(reproduce_grid(profile), base)
    if finished:  # one folder a line, for `git add` of what a session finished
        for row in rows:
            for folder in row.whole_folders:
                out.print(folder.as_posix(), highlight=False, soft_wrap=True)
        for folder in references:
            out.print(folder.as_posix(), highlight=False, soft_wrap=True)
        return
    t = Table(title=f"{base}: the {profile} grid")
    for column in ("scenario", "configuration", "trained", "whole", "conditions",
                   "episodes in progress"):  # fmt: skip
        t.add_column(column, justify="left" if column in ("scenario", "configuration") else "right")
    for row in rows:
        t.add_row(row.scenario, row.name, f"{row.trained}/{row.seeds}", f"{row.whole}/{row.seeds}",
                  f"{row.conditions}/{row.condition_jobs}", str(row.episodes))  # fmt: skip
    out.print(t)
    runs = sum(r.seeds for r in rows)
    out.print(
        f"runs trained {sum(r.trained for r in rows)} of {runs}, whole "
        f"{sum(r.whole for r in rows)} of {runs}; condition evaluations "
        f"{sum(r.conditions for r in rows)} of {sum(r.condition_jobs for r in rows)}; "
        f"reference evaluations {len(references)} of {reference_jobs}",
        highlight=False,
    )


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
    from rampbench.report.headline import splice_headline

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
