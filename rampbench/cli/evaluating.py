"""Commands that play a policy: ``evaluate``, ``render``, ``diagnose``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table

from rampbench.cli.app import (
    ConditionOption,
    DensityOption,
    ObstacleOption,
    SensingOption,
    app,
    condition_options,
    err,
    evaluate_with_progress,
    fail,
    out,
    print_summary,
    progress_bar,
    validation_message,
)
from rampbench.files import jsonable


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
    condition: ConditionOption = None,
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

    overrides = condition_options(
        condition=condition, density=density, obstacle=obstacle, sensing=sensing
    )
    if run is not None:
        if variant:
            fail("--variant goes with --method; a run folder has its own variant")
        _evaluate_run(run, episodes, seed, as_json, out_dir, overrides)
        return
    if not method or not scenario:
        fail("give --run DIR, or --method and --scenario")
    try:
        cls = get_method(method)
        spec = resolve(variant)
        config = method_overrides(variant, cls.default_config())
        env = EnvSettings(scenario=scenario, **overrides)
        settings = EvalSettings(
            method=method,
            env=env.model_copy(update=spec["env"]),  # a variant's sensing wins, as in training
            episodes=episodes,
            seed=seed,
            traces=3,
        )
    except ValidationError as exc:
        fail(validation_message(exc))
    except KeyError as exc:
        fail(str(exc.args[0]))
    from rampbench.evaluation import make_env

    probe = make_env(settings.env, cls.action_mode)
    try:
        agent = cls(probe.observation_space, probe.action_space, config=config or None, seed=seed)
    except ValueError as exc:  # a variant of another method's switches
        fail(f"variant {variant!r} does not apply to {method}: {exc}")
    if out_dir is not None:
        from rampbench.evaluation import EvaluationExistsError, finish_evaluation, start_evaluation

        try:
            start_evaluation(out_dir)
        except EvaluationExistsError as exc:
            fail(str(exc))
        except OSError as exc:
            fail(f"cannot create {out_dir}: {exc.strerror}")
    name = f"{method}+{variant}" if variant else method
    try:
        _, result = evaluate_with_progress(
            agent, settings, f"{name} on {scenario}", out_dir, variant
        )
    except OSError as exc:
        fail(f"cannot write in {out_dir}: {exc.strerror or exc}")
    if out_dir is not None:
        finish_evaluation(out_dir, result)
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result)) + "\n")
    else:
        print_summary(result)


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

    condition = condition_options(density=density, obstacle=obstacle)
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
        fail(validation_message(exc))
    except KeyError as exc:
        fail(str(exc.args[0]))
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        fail(f"cannot render: {exc}")
    err.print(f"{out}: {result['frames']} frames, {result['decisions']} decisions,"
              f" {result['outcome']}")  # fmt: skip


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
        with progress_bar(f"{label} on {config.get('scenario')}", episodes, err.is_terminal) as bar:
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
        fail(validation_message(exc))
    except (OSError, KeyError, ValueError, TypeError, AttributeError) as exc:
        fail(f"cannot evaluate run {run}: {exc}")
    if as_json:
        sys.stdout.write(json.dumps(jsonable(result)) + "\n")
    else:
        print_summary(result)
