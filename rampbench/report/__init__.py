"""Tables from evaluation folders: every number recomputed from ``eval_episodes.csv``.

An evaluation folder holds ``eval_episodes.csv`` (one row per episode) and
``eval_summary.json`` (the settings that made it: scenario, method, density, obstacle,
sensing, seeds, versions, commit). The report reads the rows, aggregates them with
:mod:`rampbench.metrics` and writes Markdown and CSV; the same folders always give
byte-identical files (no timestamps, fixed ordering and formatting).

The package, by concern: :mod:`.folders` reads the folders, :mod:`.statistics`
recomputes the numbers, :mod:`.tables` renders them, :mod:`.provenance` says where they
come from, :mod:`.figures` draws them.
"""

from __future__ import annotations

from pathlib import Path

from rampbench.files import write_text
from rampbench.report import tuning
from rampbench.report.aggregates import performance_profiles
from rampbench.report.figures import (
    conditions_figure,
    episode_gifs,
    fig2_safety_field,
    fig5_cut_in,
    fig5_traces,
    learning_curves_figure,
    outcome_bars,
)
from rampbench.report.folders import Evaluation, Run, load_evaluations, load_runs
from rampbench.report.headline import headline_markdown
from rampbench.report.statistics import condition_rows, extended_rows, reference_rows, tables_rows
from rampbench.report.tables import (
    reference_csv,
    reference_markdown,
    runs_markdown,
    tables_csv,
    tables_latex,
    tables_markdown,
)

__all__ = [
    "Evaluation", "Run", "condition_rows", "extended_rows", "load_evaluations", "load_runs",
    "reference_rows", "tables_latex", "tables_markdown", "tables_rows", "write_reference_report",
    "write_report",
]  # fmt: skip


def write_reference_report(root: Path, out_dir: Path, formats: set[str]) -> list[Path]:
    """Write ``reference.md`` / ``reference.csv`` for the evaluations under ``root``."""
    evaluations = load_evaluations(root)
    if not evaluations:
        raise FileNotFoundError(f"no evaluation folders (eval_summary.json) under {root}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt, text in (
        ("md", lambda: reference_markdown(evaluations, root)),
        ("csv", lambda: reference_csv(evaluations)),
    ):
        if fmt in formats:
            target = out_dir / f"reference.{fmt}"
            write_text(target, text(), event="report_file")
            written.append(target)
    return written


def write_report(root: Path, out_dir: Path, formats: set[str], videos: bool = False) -> list[Path]:
    """Everything ``rampbench report`` writes for the results root ``root`` (holding
    ``reference/`` and ``runs/``): tables in the asked formats and the figures; with
    ``videos`` an evaluation episode of each seed-0 PER-HRL run as a GIF."""
    reference_root, runs_root = root / "reference", root / "runs"
    references = load_evaluations(reference_root) if reference_root.is_dir() else []
    runs = load_runs(runs_root) if runs_root.is_dir() else []
    if not references and not runs:
        raise FileNotFoundError(f"no evaluations or run folders under {root}")
    out_dir.mkdir(parents=True, exist_ok=True)
    texts: list[tuple[str, str]] = []
    if references:
        if "md" in formats:
            texts.append(("reference.md", reference_markdown(references, reference_root)))
        if "csv" in formats:
            texts.append(("reference.csv", reference_csv(references)))
    if "md" in formats:
        if runs:
            texts.append(("runs.md", runs_markdown(runs, runs_root)))
        texts.append(("tables.md", tables_markdown(runs, references, root)))
        texts.append(("headline.md", headline_markdown(runs, references)))
    if "csv" in formats:
        texts.append(("tables.csv", tables_csv(runs, references)))
    if "tex" in formats:
        texts.append(("tables.tex", tables_latex(runs, references, root)))
    if tuning.has_sweep(runs):
        from rampbench.scenarios import SCENARIOS

        # the sweep is defined on every scenario: a method is decided once all are in
        if "md" in formats:
            texts.append(("tuning.md", tuning.tuning_markdown(runs, SCENARIOS, runs_root)))
        texts.append(("tuning.json", tuning.tuning_json(runs, SCENARIOS)))
    written = []
    for name, text in texts:
        target = out_dir / name
        write_text(target, text, event="report_file")
        written.append(target)
    figures = out_dir / "figures"
    if runs:
        written.append(learning_curves_figure(runs, figures / "learning_curves.png"))
    else:  # what earlier runs left would no longer match the folders
        for stale in (out_dir / "runs.md", figures / "learning_curves.png"):
            stale.unlink(missing_ok=True)
    written.append(outcome_bars(tables_rows(runs, references), figures / "outcomes.png"))
    conditions = conditions_figure(condition_rows(runs, references), figures / "conditions.png")
    if conditions is not None:
        written.append(conditions)
    fig5 = fig5_cut_in(fig5_traces(runs, reference_root), figures / "fig5_cut_in.png")
    if fig5 is not None:
        written.append(fig5)
    written.append(fig2_safety_field(figures / "fig2_safety_field.png"))
    written += performance_profiles(runs, figures)
    if videos:
        written += episode_gifs(runs, figures)
    return written
