"""The learning-rate sweep read back from its run folders: each run's criterion, each
method's choice, and ``tuning.md`` / ``tuning.json`` (the protocol and the grid:
:mod:`rampbench.tuning`)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

from rampbench.report import frames
from rampbench.report.folders import Run
from rampbench.tuning import LR_SCALES, MARGIN_SE
from rampbench.variants import LR_SCALE_VARIANTS, learning_rate_keys

_SCALE_OF = {variant: scale for scale, variant in LR_SCALE_VARIANTS.items()}


def lr_scale(run: Run) -> float | None:
    """The learning-rate scale of a run (None: not a run of the sweep's variants)."""
    return _SCALE_OF.get(str(run.config.get("variant") or ""))


def _late_validations(run: Run) -> list[float]:
    half = int(run.config["episodes"]) / 2
    return [float(v["success_rate"]) for v in run.validation if float(v["episode"]) > half]


def criterion(run: Run) -> float:
    """Mean greedy validation success (%) over the second half of training; NaN
    without a validation there."""
    late = _late_validations(run)
    return sum(late) / len(late) if late else math.nan


def criterion_episodes(run: Run) -> int:
    """How many greedy validation episodes the criterion averages."""
    per_validation = int(run.config.get("validation", {}).get("episodes", 0))
    return len(_late_validations(run)) * per_validation


def _score_variance(rates: list[float], episodes: list[int]) -> float:
    """Variance (%²) of the mean over scenarios of binomial success rates (%), with
    (x + 1) / (n + 2) for p so that 0 % and 100 % are not certain."""
    total = 0.0
    for rate, n in zip(rates, episodes, strict=True):
        p = (rate / 100 * n + 1) / (n + 2)
        total += 1e4 * p * (1 - p) / max(n, 1)
    return total / len(rates) ** 2


def choose(runs: list[Run], scenarios: Iterable[str]) -> dict[str, dict]:
    """Per method: each scale's criterion per scenario, its score, and the chosen scale
    (None until every scale has a finished run on every scenario)."""
    scenarios = list(scenarios)
    out: dict[str, dict] = {}
    for run in runs:
        scale = lr_scale(run)
        if scale is None or not run.done:
            continue
        entry = out.setdefault(run.config["method"],
                               {"criteria": {}, "episodes": {}, "learning_rates": {}})  # fmt: skip
        entry["criteria"].setdefault(scale, {}).setdefault(run.scenario, []).append(criterion(run))
        entry["episodes"].setdefault(scale, {}).setdefault(run.scenario, []).append(
            criterion_episodes(run)
        )
        if scale == 1.0 or not entry["learning_rates"]:  # the defaults: x1's, or x s / s
            cfg = run.config.get("method_config", {})
            entry["learning_rates"] = {k: cfg[k] / scale for k in learning_rate_keys(cfg)}
    for entry in out.values():
        scores: dict[float, float] = {}
        variances: dict[float, float] = {}
        for scale in LR_SCALES:
            per_scenario = entry["criteria"].get(scale, {})
            if all(s in per_scenario for s in scenarios):
                values = [sum(per_scenario[s]) / len(per_scenario[s]) for s in scenarios]
                scores[scale] = sum(values) / len(values)
                n = [sum(entry["episodes"][scale][s]) for s in scenarios]
                variances[scale] = math.nan if math.isnan(scores[scale]) else (
                    _score_variance(values, n))  # fmt: skip
        entry["scores"] = scores
        entry["standard_errors"] = {s: math.sqrt(v) for s, v in variances.items()}
        complete = len(scores) == len(LR_SCALES) and not any(math.isnan(v) for v in scores.values())
        entry["chosen"] = None
        if complete:
            clear = [s for s in LR_SCALES if s != 1.0 and scores[s] - scores[1.0]
                     > MARGIN_SE * math.sqrt(variances[s] + variances[1.0])]  # fmt: skip
            entry["chosen"] = max(clear, key=lambda s: (scores[s], -s)) if clear else 1.0
    return out


def _cell(values: list[float] | None) -> str:
    if not values:
        return "–"
    v = sum(values) / len(values)
    return "n/a" if math.isnan(v) else f"{v:.1f}"


def _score_cell(score: float | None, se: float | None) -> str:
    if score is None:
        return "–"
    if math.isnan(score):
        return "n/a"
    return f"{score:.1f} ± {se:.1f}" if se is not None and not math.isnan(se) else f"{score:.1f}"


def tuning_markdown(runs: list[Run], scenarios: Iterable[str], root: Path) -> str:
    """The sweep's table: criterion per scenario and scale, score, choice."""
    scenarios = list(scenarios)
    sweep = [r for r in runs if lr_scale(r) is not None and r.done]
    choice = choose(sweep, scenarios)
    profiles = sorted({str(r.config.get("profile", "?")) for r in sweep}) or ["–"]
    episodes = sorted({int(r.config["episodes"]) for r in sweep})
    seeds = sorted({r.seed for r in sweep})
    commits = sorted({str(r.config.get("git_commit", "?")) for r in sweep})
    validation = sorted({(int(r.config.get("validation", {}).get("every", 0)),
                          int(r.config.get("validation", {}).get("episodes", 0)))
                         for r in sweep})  # fmt: skip
    lines = [
        "# Learning-rate sweep: the same small budget for every method",
        "",
        f"Generated by `rampbench report` from `{root.as_posix()}`.",
        "",
        f"- Profile: {', '.join(profiles)}; {', '.join(map(str, episodes)) or '–'} training "
        f"episodes per run; seeds {', '.join(map(str, seeds)) or '–'}; finished runs: "
        f"{len(sweep)}; commits: {', '.join(commits) or '–'}.",
        "- Each method's learning rates (every `lr` / `*_lr` key) scaled by "
        f"{', '.join(f'{s:g}' for s in LR_SCALES)}. Criterion: mean greedy validation "
        "success (%) over the second half of training (validation every / episodes: "
        f"{', '.join(f'{e}/{n}' for e, n in validation) or '–'}; validation seeds, never "
        "the evaluation seeds). Score: the mean over the scenarios, ± its binomial standard "
        f"error; another scale replaces the default (x1) only when its score is higher by "
        f"more than {MARGIN_SE:g} standard errors of the difference, the highest such scale "
        "winning.",
        "",
    ]
    cells = []
    for method in sorted(choice):
        entry = choice[method]
        rates = ", ".join(f"{k} {v:g}" for k, v in entry["learning_rates"].items()) or "–"
        for scale in LR_SCALES:
            per_scenario = entry["criteria"].get(scale, {})
            score = entry["scores"].get(scale)
            mark = "**yes**" if entry["chosen"] == scale else ""
            if entry["chosen"] is None and scale == LR_SCALES[-1]:
                mark = "(incomplete)"
            score_text = _score_cell(score, entry["standard_errors"].get(scale))
            per = [_cell(per_scenario.get(s)) for s in scenarios]
            first = rates if scale == LR_SCALES[0] else ""
            cells.append([method, first, f"x{scale:g}", *per, score_text, mark])
    columns = ["method", "learning rates at x1", "scale", *scenarios, "score", "chosen"]
    lines += frames.markdown(frames.table(columns, cells))
    undecided = [m for m, e in choice.items() if e["chosen"] is None]
    off_default = [m for m, e in choice.items() if e["chosen"] not in (None, 1.0)]
    lines += [""]
    if undecided:
        lines.append(
            f"Not decided yet (a run missing or without validation): {', '.join(undecided)}."
        )
    if off_default:
        lines.append(
            "Chosen scale differs from the swept default for: "
            + ", ".join(f"{m} (x{choice[m]['chosen']:g})" for m in off_default)
            + ". The sweep does not change defaults; a commit does, and runs record their rates."
        )
    defaults = [m for m, e in choice.items() if e["chosen"] == 1.0]
    if defaults:
        lines.append(f"Default learning rates chosen for: {', '.join(sorted(defaults))}.")
    decided = sorted(m for m, e in choice.items() if e["chosen"] is not None)
    if decided:
        lines += ["", "The defaults in this code (`default_config`) against the choice:", ""]
        for m in decided:
            adopted = adopted_in_defaults(m, choice[m])
            current = ", ".join(f"{k} {v:g}" for k, v in current_learning_rates(m).items())
            state = {True: "the chosen rates", False: "**not** the chosen rates",
                     None: "method not installed"}[adopted]  # fmt: skip
            lines.append(f"- {m}: {current or '–'} — {state}.")
    from rampbench.agents import available_methods

    absent = [m for m, cls in available_methods().items() if cls.trainable and m not in choice]
    if absent:
        lines += ["", f"No finished sweep run yet: {', '.join(absent)}."]
    return "\n".join(lines) + "\n"


def chosen_learning_rates(entry: dict) -> dict[str, float]:
    """The learning rates the choice stands for: the swept x1 rates times the chosen scale."""
    return {k: v * entry["chosen"] for k, v in entry["learning_rates"].items()}


def current_learning_rates(method: str) -> dict[str, float]:
    """The method's learning rates in this code's ``default_config`` ({} if not installed)."""
    from rampbench.agents import available_methods

    cls = available_methods().get(method)
    if cls is None:
        return {}
    cfg = cls.default_config()
    return {k: float(cfg[k]) for k in learning_rate_keys(cfg)}


def adopted_in_defaults(method: str, entry: dict) -> bool | None:
    """Whether this code's defaults are the chosen rates (None: undecided or not installed)."""
    current = current_learning_rates(method)
    if entry["chosen"] is None or not current:
        return None
    chosen = chosen_learning_rates(entry)
    return current.keys() == chosen.keys() and all(
        math.isclose(current[k], chosen[k], rel_tol=1e-9) for k in chosen
    )


def tuning_json(runs: list[Run], scenarios: Iterable[str]) -> str:
    choice = choose([r for r in runs if lr_scale(r) is not None and r.done], scenarios)
    data = {
        method: {
            "chosen_scale": e["chosen"],
            "learning_rates_at_x1": e["learning_rates"],
            "current_default_learning_rates": current_learning_rates(method),
            "adopted_in_defaults": adopted_in_defaults(method, e),
            "scores": {f"{s:g}": _number(v) for s, v in e["scores"].items()},
            "standard_errors": {f"{s:g}": _number(v) for s, v in e["standard_errors"].items()},
            "margin_standard_errors": MARGIN_SE,
            "criteria": {
                f"{s:g}": {sc: [_number(x) for x in xs] for sc, xs in per.items()}
                for s, per in e["criteria"].items()
            },  # fmt: skip
        }
        for method, e in sorted(choice.items())
    }
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def _number(x: float) -> float | None:
    return None if math.isnan(x) else round(x, 3)


def has_sweep(runs: list[Run]) -> bool:
    """Whether the runs hold the sweep: a non-default learning-rate scale among them."""
    return any(lr_scale(r) not in (None, 1.0) for r in runs)
