"""The report's figures: learning curves, outcome bars, success per traffic condition
between floor and ceiling, Fig. 2 (the safety field) and Fig. 5 (a cut-in's speed and
lane).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from rampbench import metrics, trace_files
from rampbench.files import write_bytes
from rampbench.report.folders import Run
from rampbench.report.statistics import (
    FULL_METHOD,
    TABLES,
    best_constant,
    interval,
    label_order,
)
from rampbench.scenarios.conditions import MIXTURE, condition_names


def fig5_traces(runs: list[Run], reference_root: Path) -> list[Path]:
    """Where to look for a cut-in with a merge: PER-HRL's evaluation traces by seed,
    then the rule-based reference's (the only traces runs keep: ``runs.kept_traces``,
    and of PER-HRL's runs those that keep their weights: ``verification.slim_root``)."""
    dirs = [
        r.path / "traces"
        for r in sorted(runs, key=lambda r: r.seed)
        if r.scenario == "cut-in" and r.label == FULL_METHOD and r.path is not None
    ]
    dirs.append(reference_root / "cut-in" / "rule-based" / "medium" / "traces")
    return [d for d in dirs if d.is_dir()]


def learning_curves_figure(runs: list[Run], path: Path) -> Path:
    """Success over training episodes: per method the mean over seeds of a moving-window
    training rate, with a 95 % bootstrap band over seeds, and the mean greedy validation
    success (dots; what the policy selection saw); comparison and ablation panels."""
    plt = pyplot()
    scenarios = sorted({r.scenario for r in runs})
    kinds = (("comparison", lambda lab: "+" not in lab),
             ("ablation", lambda lab: lab.startswith(FULL_METHOD)))  # fmt: skip
    fig, axes = plt.subplots(len(scenarios), 2, figsize=(12, 3.8 * len(scenarios)),
                             squeeze=False)  # fmt: skip
    for i, scenario in enumerate(scenarios):
        for j, (kind, wanted) in enumerate(kinds):
            ax = axes[i][j]
            groups: dict[str, list[Run]] = {}
            for r in runs:
                if r.scenario == scenario and wanted(r.label) and r.train:
                    groups.setdefault(r.label, []).append(r)
            for label in sorted(groups, key=label_order):
                n = min(len(r.train) for r in groups[label])
                window = max(1, min(50, n // 5))
                curves = []
                for r in groups[label]:
                    flags = np.array([float(x["outcome"] == "success") for x in r.train[:n]])
                    csum = np.concatenate([[0.0], np.cumsum(flags)])
                    curves.append(100 * (csum[window:] - csum[:-window]) / window)
                arr = np.array(curves)
                x = np.arange(window, n + 1)
                mean = arr.mean(axis=0)
                line = ax.plot(x, mean, label=f"{label} (n={len(arr)})")[0]
                if len(arr) > 1:
                    rng = np.random.default_rng(0)
                    means = arr[rng.integers(0, len(arr), size=(1000, len(arr)))].mean(axis=1)
                    lo, hi = np.quantile(means, [0.025, 0.975], axis=0)
                    ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2)
                # greedy validation (the policy selection's evidence), mean over seeds
                by_episode: dict[float, list[float]] = {}
                for r in groups[label]:
                    for v in r.validation:
                        by_episode.setdefault(float(v["episode"]), []).append(
                            float(v["success_rate"])
                        )
                if by_episode:
                    ep = sorted(by_episode)
                    ax.plot(ep, [np.mean(by_episode[e]) for e in ep], "o--", ms=3, lw=0.8,
                            color=line.get_color(), alpha=0.8)  # fmt: skip
            ax.set_title(f"{scenario} {kind}: success in training and validation")
            ax.set_xlabel("training episode")
            ax.set_ylabel("success %")
            ax.set_ylim(0, 100)
            ax.grid(alpha=0.3)
            if groups:
                ax.legend(fontsize=7, title="line: training; dots: greedy validation",
                          title_fontsize=7)  # fmt: skip
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    plt.close(fig)
    return path


# -- figures --------------------------------------------------------------------------
def save_png(fig, path: Path) -> None:
    """A figure as PNG, atomically (no software tag: the same figure, the same bytes), in
    a 256-colour palette: a third of the bytes of full colour, and every regenerated
    report adds its figures to the repository's history again."""
    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    picture = Image.open(buffer).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    packed = io.BytesIO()
    picture.save(packed, format="PNG", optimize=True)
    write_bytes(path, packed.getbuffer(), event="report_file")


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig2_safety_field(path: Path, seed: int = 10_000) -> Path:
    """The paper's Fig. 2: the safety field E around the ego on a cut-in scene with the
    parked obstacle, at the moment the ego reaches the acceleration lane."""
    from rampbench.features.safety_field import field_grid
    from rampbench.scenarios import make

    env = make("cut-in", {"obstacle": True, "action_mode": "command"})
    obs, _ = env.reset(seed=seed)
    while obs["ego"][0] < env.layout.zone[0] + 10:  # drive along the ramp
        obs, _, term, trunc, _ = env.step(np.array([0.0, 30.0, 20.0], np.float32))
        if term or trunc:
            break
    xs, ys = np.linspace(-60, 80, 281), np.linspace(-12, 6, 91)
    grid = field_grid(obs, xs, ys)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.2))
    im = ax.pcolormesh(xs, ys, np.log1p(grid), shading="auto", cmap="magma")
    veh = obs["vehicles"][obs["mask"] > 0]
    ax.scatter(veh[:, 0], veh[:, 1], s=12, c="cyan", label="sensed vehicles")
    st = obs["statics"][obs["statics_mask"] > 0]
    ax.scatter(st[:, 0], st[:, 1], marker="s", s=20, c="lime", label="static objects")
    ax.scatter([0], [0], marker="*", s=80, c="white", label="ego")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[-1], ys[0])  # highway-env's y grows to the right of the road
    ax.set_xlabel("longitudinal offset from the ego [m]")
    ax.set_ylabel("lateral offset [m]")
    ax.set_title("Driving-safety field log(1 + E), E = E_l + E_s + E_k (eqs. 1-4)")
    fig.colorbar(im, ax=ax)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    plt.close(fig)
    return path


def fig5_cut_in(trace_dirs: list[Path], path: Path) -> Path | None:
    """The paper's Fig. 5: speed of the ego and of the rear vehicle in the target lane
    during a cut-in, and both trajectories — from the first evaluation trace (in the
    order of ``trace_dirs``) with a completed merge and a vehicle behind it."""
    candidates = [p for d in trace_dirs for p in trace_files.ego_tables(d)]
    for ego_table in candidates:
        ego_rows = trace_files.read_table(ego_table)
        lane = np.array([r["lane_id"] for r in ego_rows])
        target = np.array([r["target_lane_id"] for r in ego_rows])
        lat = np.array([r["lat_to_target"] for r in ego_rows])
        events = metrics.lane_change_events(lane, target, lat)
        if not events:
            continue
        ev = events[0]
        others = trace_files.read_table(trace_files.sibling(ego_table, "others"))
        t_end, x_end = ego_rows[ev.end]["t"], ego_rows[ev.end]["x"]
        behind = [o for o in others if o["t"] == t_end and o["lane_id"] == ev.to_lane
                  and o["x"] < x_end]  # fmt: skip
        if not behind:
            continue
        rear = max(behind, key=lambda o: o["x"])["vid"]
        rear_rows = sorted((o for o in others if o["vid"] == rear), key=lambda o: o["t"])
        plt = pyplot()
        fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.6))
        a.plot([r["t"] for r in ego_rows], [r["speed"] * 3.6 for r in ego_rows], label="ego")
        a.plot([r["t"] for r in rear_rows], [r["speed"] * 3.6 for r in rear_rows],
               label="rear vehicle in the target lane")  # fmt: skip
        for k in (ev.start, ev.end):
            a.axvline(ego_rows[k]["t"], color="grey", ls=":")
        a.set_xlabel("t [s]")
        a.set_ylabel("speed [km/h]")
        a.set_title("(a) speeds (dotted: lane change start / end)")
        a.legend(fontsize=8)
        b.plot([r["x"] for r in ego_rows], [r["y"] for r in ego_rows], label="ego")
        b.plot([r["x"] for r in rear_rows], [r["y"] for r in rear_rows], label="rear vehicle")
        b.invert_yaxis()
        b.set_xlabel("x [m]")
        b.set_ylabel("y [m]")
        b.set_title("(b) trajectories")
        b.legend(fontsize=8)
        source = ego_table.parent.parent
        fig.suptitle(f"cut-in, {source.parent.name}/{source.name}, evaluation episode "
                     f"{trace_files.seed_of(ego_table)}")  # fmt: skip
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        save_png(fig, path)
        plt.close(fig)
        return path
    return None


def outcome_bars(rows: list[dict], path: Path) -> Path:
    """Outcome rates (mean over seeds) per method, one panel per table."""
    plt = pyplot()
    tables = list(TABLES)
    fig, axes = plt.subplots(1, len(tables), figsize=(4.2 * len(tables), 3.8), squeeze=False)
    colours = {"success": "tab:green", "collision": "tab:red", "timeout": "tab:orange",
               "off_road": "tab:grey"}  # fmt: skip
    for ax, table in zip(axes[0], tables, strict=True):
        sel = [r for r in rows if r["table"] == table]
        names = [r["method"] for r in sel]
        bottom = np.zeros(len(sel))
        for key in colours:
            vals = np.nan_to_num(np.array([metrics.nanmean(r[key]) for r in sel]))
            ax.bar(names, vals, bottom=bottom, color=colours[key], label=key)
            bottom += vals
        ax.set_title(f"Table {table}: {TABLES[table][0]} {TABLES[table][1]}")
        ax.set_ylim(0, 100)
        ax.set_ylabel("% of evaluation episodes")
        ax.tick_params(axis="x", rotation=60, labelsize=7)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    plt.close(fig)
    return path


def conditions_figure(rows: list[dict], path: Path) -> Path | None:
    """Where decisions matter, condition by condition: per scenario and traffic
    condition (the mixture first) a grey bar from the best constant policy (the floor
    that never looks at traffic) to the privileged driver (the ceiling), each learner's
    mean success over seeds with its 95 % bootstrap interval on it, and random as a
    cross. ``rows``: :func:`~rampbench.report.statistics.condition_rows`. None: no
    evaluation on the mixture yet, or no floor and ceiling to place it between."""
    order = {name: k for k, name in enumerate(condition_names())}
    rows = [r for r in rows if r["condition"] in order]
    methods = {r["method"] for r in rows}
    framed = "privileged" in methods and any(m.startswith("constant+") for m in methods)
    if not framed or not any(r["condition"] == MIXTURE for r in rows):
        return None
    trained = {r["method"] for r in rows if r["kind"] == "trained"}
    learners = sorted((m for m in trained if "+" not in m), key=label_order)
    scenarios = sorted({r["scenario"] for r in rows})
    plt = pyplot()
    fig, axes = plt.subplots(len(scenarios), 1, figsize=(13, 3.6 * len(scenarios)),
                             squeeze=False)  # fmt: skip
    width = 0.7 / max(1, len(learners))
    for ax, scenario in zip(axes[:, 0], scenarios, strict=True):
        here = [r for r in rows if r["scenario"] == scenario]
        conditions = sorted({r["condition"] for r in here}, key=order.__getitem__)
        for x, condition in enumerate(conditions):
            sel = {r["method"]: r for r in here if r["condition"] == condition}
            floor = best_constant(list(sel.values()))
            if floor is not None and "privileged" in sel:
                low, high = interval(floor, "success")[0], interval(sel["privileged"], "success")[0]
                ax.bar(x, high - low, bottom=low, width=0.8, color="0.88",
                       label="best constant → privileged" if x == 0 else None)  # fmt: skip
            if "random" in sel:
                ax.plot(x, interval(sel["random"], "success")[0], "x", color="0.4",
                        label="random" if x == 0 else None)  # fmt: skip
        for k, method in enumerate(learners):
            xs: list[float] = []
            means: list[float] = []
            errors: list[list[float]] = [[], []]  # below and above the mean
            for x, condition in enumerate(conditions):
                row = next((r for r in here if r["condition"] == condition
                            and r["method"] == method), None)  # fmt: skip
                if row is None:
                    continue
                mean, lo, hi = interval(row, "success")
                xs.append(x - 0.35 + width * (k + 0.5))
                means.append(mean)
                errors[0].append(0.0 if np.isnan(lo) else mean - lo)
                errors[1].append(0.0 if np.isnan(hi) else hi - mean)
            seeds = max((len(r["seeds"]) for r in here if r["method"] == method), default=0)
            ax.errorbar(xs, means, yerr=errors, fmt="o", ms=4, capsize=2, lw=1,
                        label=f"{method} (n={seeds})")  # fmt: skip
        ax.set_xticks(range(len(conditions)), conditions, rotation=20, fontsize=8)
        ax.set_ylim(0, 102)
        ax.set_ylabel("success %")
        ax.set_title(f"{scenario}: success per traffic condition, between floor and ceiling")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    plt.close(fig)
    return path


VIDEO_SEED = 10_000  # the first evaluation episode: its outcome is in eval_episodes.csv


def episode_gifs(runs: list[Run], figures: Path) -> list[Path]:
    """``episode_<scenario>.gif``: evaluation episode 10 000 of each scenario's seed-0
    PER-HRL run, with the render overlays (field, attention, decisions), every 2nd
    simulation frame."""
    from rampbench.render import render_run

    written = []
    for run in sorted(runs, key=lambda r: r.scenario):
        if run.label != "per-hrl" or run.seed != 0 or run.path is None or not run.eval:
            continue
        if not (run.path / "policy.pt").exists():  # a folder made without its weights
            continue
        path = figures / f"episode_{run.scenario}.gif"
        render_run(run.path, path, seed=VIDEO_SEED, every=2)
        written.append(path)
    return written
