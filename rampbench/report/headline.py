"""The README's headline block: what ``rampbench report`` writes as ``headline.md``
and splices between the README's markers."""

from __future__ import annotations

from rampbench import shared_parts
from rampbench.report import frames
from rampbench.report.folders import Evaluation, Run
from rampbench.report.statistics import best_constant, condition_rows, interval, tables_rows
from rampbench.report.tables import cell, fmt, n_cell
from rampbench.scenarios.conditions import MIXTURE

HEADLINE_START = "<!-- headline: rampbench report writes this block; do not edit -->"
HEADLINE_END = "<!-- headline end -->"


def headline_markdown(runs: list[Run], references: list[Evaluation]) -> str:
    """The README's headline (``headline.md``): per scenario, success on the benchmark's
    mixture and on the paper's condition (medium density, Tables I and II) with its ΔV
    and the paper's values, for every method beside the best constant policy (the
    floor that never looks at traffic) and the privileged driver (the ceiling), and
    how many of the grid's runs each row rests on."""
    table_rows = tables_rows(runs, references)
    paper = {(r["table"], r["method"]): r for r in table_rows}
    by_condition = {(r["scenario"], r["condition"], r["method"]): r
                    for r in condition_rows(runs, references)}  # fmt: skip
    methods = [r["method"] for r in table_rows if r["table"] == "I"]
    trained = [m for m in methods if paper[("I", m)]["kind"] != "reference"]
    floors = [m for m in methods if m not in trained]
    done = [r for r in runs if r.eval and "+" not in r.label]
    parts = sorted({shared_parts.of_run(r.config) for r in done}
                   | {shared_parts.of_evaluation(e.settings) for e in references})  # fmt: skip
    episodes = sorted({len(r.eval) for r in done} | {len(e.rows) for e in references})
    scenarios = (("I", "cut-in"), ("II", "cut-out"))

    def floor(scenario: str, condition: str) -> dict | None:
        return best_constant([r for (s, c, _), r in by_condition.items()
                              if s == scenario and c == condition])  # fmt: skip

    def success(scenario: str, condition: str, method: str) -> str:
        row = by_condition.get((scenario, condition, method))
        return "–" if row is None else cell(row, "success")

    columns = ["method", "n"]
    for _, scenario in scenarios:
        columns += [f"{scenario} mixture success %", f"{scenario} success %",
                    f"{scenario} success % (paper)", f"{scenario} ΔV km/h",
                    f"{scenario} ΔV km/h (paper)"]  # fmt: skip
    body: list[list[str]] = []
    for method in [*trained, "best constant", "privileged", *floors]:
        cells, counts = [], []
        for table, scenario in scenarios:
            if method == "best constant":
                mix, medium = floor(scenario, MIXTURE), floor(scenario, "medium")
                cells += [_named(mix), _named(medium), "–", "–", "–"]
                counts.append("ref" if mix or medium else "–")
                continue
            row = paper.get((table, method)) or by_condition.get((scenario, "medium", method))
            cells += [success(scenario, MIXTURE, method),
                      "–" if row is None else cell(row, "success"),
                      fmt(row["paper_success"]) if row and "paper_success" in row else "–",
                      "–" if row is None else cell(row, "dv"),
                      fmt(row["paper_dv"]) if row and "paper_dv" in row else "–"]  # fmt: skip
            counts.append("–" if row is None else n_cell(row))
        n = "ref" if "ref" in counts else counts[0] if len(set(counts)) == 1 else " / ".join(counts)
        body.append([method, n, *cells])
    seeds = sorted({r.seed for r in done})
    lines = [
        *frames.markdown(frames.table(columns, body)),
        "",
        "Success on the mixture (the benchmark's traffic: drivers who may not yield, "
        "platoons, a parked car, `docs/traffic.md`) and on the paper's condition (medium "
        "density, the paper's Tables I and II) with its ΔV. n: training seeds "
        f"({', '.join(map(str, seeds)) or 'none yet'}; a dash: not run yet), ref: a "
        "reference evaluation on the same episodes. Best constant: of the nine policies "
        "that keep one target until a change is allowed and then change at one, the best "
        "in that column (which, in brackets); privileged: a driver that reads every "
        "vehicle's true state and whether it yields. Held-out episodes per evaluation: "
        + (", ".join(map(str, episodes)) or "–")
        + "; shared parts "
        + (", ".join(shared_parts.describe(p) for p in parts) or "–")
        + ". Intervals, every condition, the paired comparisons and the findings: "
        "`tables.md`.",
    ]
    return "\n".join(lines) + "\n"


def _named(row: dict | None) -> str:
    """A best constant policy's success, with which one it is."""
    if row is None:
        return "–"
    return f"{fmt(interval(row, 'success')[0])} ({row['method'].removeprefix('constant+')})"


def splice_headline(document: str, headline: str) -> str:
    """``document`` with the text between the headline markers replaced by ``headline``
    (a ValueError when the markers are missing)."""
    start, end = document.find(HEADLINE_START), document.find(HEADLINE_END)
    if start < 0 or end < start:
        raise ValueError(f"no headline block: put {HEADLINE_START!r} and {HEADLINE_END!r} in it")
    head = document[: start + len(HEADLINE_START)]
    return head + "\n" + headline + document[end:]
