"""Reading evaluation folders (``eval_episodes.csv`` + ``eval_summary.json``) and run
folders (config, training and validation rows, selection, evaluation); rows kept
compressed (``.csv.xz``, or ``.csv.gz`` from before; ``rampbench slim``) read alike.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from rampbench import metrics
from rampbench.files import marked_unfinished, read_csv_rows, rows_file
from rampbench.scenarios.conditions import condition_names

# the tables' order: the previous version's conditions first (as they were), then the
# mixture and the named conditions of traffic 3
CONDITION_ORDER = {
    name: k
    for k, name in enumerate(dict.fromkeys(("medium", "obstacle", "low", "high",
                                            *condition_names())))
}  # fmt: skip


METHOD_ORDER = {"rule-based": 0, "random": 9}


@dataclass(frozen=True)
class Evaluation:
    """One evaluation folder: its settings and its per-episode rows."""

    path: Path
    settings: dict
    rows: list[dict]

    @property
    def condition(self) -> str:
        return condition_of(self.settings)

    @cached_property
    def summary(self) -> dict[str, float]:
        """``metrics.summarize`` of its rows, made once for the many tables that read it."""
        return metrics.summarize(self.rows)


def condition_of(settings: dict) -> str:
    """The traffic condition of recorded settings: the named one (since traffic 3), else
    (before, or a density given alone) the obstacle variant or the density."""
    if settings.get("condition"):
        return str(settings["condition"])
    if settings.get("obstacle"):
        return "obstacle"
    return str(settings.get("density", "medium"))


def number(value: str):
    try:
        return float(value)
    except ValueError:
        return value


def load_evaluations(root: Path) -> list[Evaluation]:
    """Every complete evaluation folder below ``root`` (both files present)."""
    found = []
    for summary in sorted(root.rglob("eval_summary.json")):
        rows = read_rows(summary.with_name("eval_episodes.csv"))
        settings = json.loads(summary.read_text(encoding="utf-8"))
        if rows:
            found.append(Evaluation(summary.parent, settings, rows))
    return found


# -- trained runs -----------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One run folder: its config, training rows, validation rows and greedy evaluation."""

    path: Path
    config: dict
    train: list[dict]
    eval: list[dict]
    validation: list[dict]
    done: bool
    conditions: dict[str, list[dict]] = field(default_factory=dict)  # obstacle, low, high

    @property
    def scenario(self) -> str:
        return str(self.config["scenario"])

    @property
    def seed(self) -> int:
        return int(self.config["seed"])

    @property
    def label(self) -> str:
        c = self.config
        return f"{c['method']}+{c['variant']}" if c.get("variant") else str(c["method"])

    @property
    def evaluated(self) -> list[tuple[str, list[dict]]]:
        """(condition, episode rows) of each evaluation: the run's own, under the
        condition it trained on, first, then ``conditions/`` by name."""
        return [(condition_of(self.config.get("env_settings", {})), self.eval),
                *self.conditions.items()]  # fmt: skip

    @cached_property
    def summaries(self) -> list[dict[str, float]]:
        """``metrics.summarize`` of each of :attr:`evaluated` (in its order; {} where it
        has no rows), made once for the many tables that read them."""
        return [metrics.summarize(rows) if rows else {} for _, rows in self.evaluated]


def read_rows(path: Path) -> list[dict]:
    """A CSV's rows (or its compressed twin's, ``files.read_csv_rows``), numbers parsed."""
    return [{k: number(v) for k, v in r.items()} for r in read_csv_rows(path)]


def load_runs(root: Path) -> list[Run]:
    """Run folders below ``root`` (a ``config.json`` beside a ``train_episodes.csv``);
    the evaluation counts only once the run is ``DONE``. A run still training is left
    out: it is hidden from git until it ends (``files.mark_unfinished``), and a report
    reads what would be committed, so that it regenerates from a clone
    (``rampbench status`` counts the runs under way)."""
    runs = []
    for config_path in sorted(root.rglob("config.json")):
        folder = config_path.parent
        if rows_file(folder / "train_episodes.csv") is None or marked_unfinished(folder):
            continue
        done = (folder / "DONE").exists()
        runs.append(
            Run(
                path=folder,
                config=json.loads(config_path.read_text(encoding="utf-8")),
                train=read_rows(folder / "train_episodes.csv"),
                eval=read_rows(folder / "eval_episodes.csv") if done else [],
                validation=read_rows(folder / "validation.csv"),
                done=done,
                conditions={
                    c.parent.name: read_rows(c.with_name("eval_episodes.csv"))
                    for c in sorted((folder / "conditions").glob("*/eval_summary.json"))
                }
                if done
                else {},
            )  # fmt: skip
        )
    return runs


def training_seconds(rows: list[dict]) -> float:
    """Wall time of a run's training from its episode rows, over resumes: a resumed
    process counts ``wall_time_s`` from 0 again, so each stretch's last value is added."""
    total, last = 0.0, math.nan
    for row in rows:
        wall = float(row.get("wall_time_s", math.nan))
        if wall < last:  # a resumed process's first episode
            total += last
        last = wall
    return total + last if rows else math.nan


def training_minutes(run: Run) -> float:
    return training_seconds(run.train) / 60.0
