"""Kill in the writes: SIGKILL a small grid in the middle of the writes that matter,
resume each time, and compare the result with an uninterrupted grid's.

The grid: ``rampbench train`` of PER-HRL (smoke budget with validation and a checkpoint
every episode) and its evaluation, an evaluation of one run under another condition
(low density), then ``rampbench report``. A kill is not a timer (most of a launch is
imports): each launch carries ``RAMPBENCH_KILL_AT=event:n`` and the process kills
itself half-way through its n-th write of that event (:mod:`rampbench.files`) — a
checkpoint, a training row, a validation's or selection's JSON, an evaluation row, a
report file. Each kill is logged by the dying process, so the soak counts its hits per
target and a target that was never reached is a failure, not a silent pass. Compared at
the end: every episode and evaluation CSV (but wall-time columns), ``selection.json``,
the evaluation summaries (but wall time), the report's tables (byte for byte), and that
no temporary file is left.

    python benchmarks/kill_soak.py [--kills 20] [--seed 0] [--episodes 16] [--out FILE]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

WALL = {"wall_time_s", "episode_time_s"}
TINY = {"learning_starts": 16, "batch_size": 8, "buffer_size": 2000, "train_every": 1,
        "target_update": 5, "hidden": 16, "gat_dim": 8}  # fmt: skip
GRID = (
    "import sys\n"
    "from rampbench import cli\n"
    "from rampbench.config import PROFILES\n"
    f"PROFILES['smoke'].method_config.update({TINY!r})\n"
    "sys.argv = ['rampbench', *sys.argv[1:]]\n"
    "cli.main()\n"
)


def _steps(episodes: int, seeds: str = "0,1") -> list[list[str]]:
    """The grid's commands, run in the parent of its root ``grid`` (the report quotes
    the root it read, so both grids go by the same relative name)."""
    train = ["train", "--method", "per-hrl", "--scenario", "cut-in", "--profile", "smoke",
             "--episodes", str(episodes), "--seeds", seeds, "--checkpoint-every", "1",
             "--validate-every", "2", "--validate-episodes", "1", "--out", "grid/runs",
             "--resume"]  # fmt: skip
    run = "grid/runs/cut-in/per-hrl/seed0"
    condition = ["evaluate", "--run", run, "--density", "low", "--episodes", "3",
                 "--out", f"{run}/conditions/low"]  # fmt: skip
    return [train, condition, ["report", "--root", "grid", "--format", "md,csv"]]


# the writes each step can be killed in, and how far into a launch the n-th one may be
# (n drawn from 1..limit): every target is reached by an uninterrupted launch of its step
TARGETS = {
    "train": {"checkpoint": 2, "training_row": 2, "json": 1, "evaluation_row": 2},
    "evaluate": {"evaluation_row": 3, "json": 1},
    "report": {"report_file": 3},
}
# how a soak's kills are shared out: most where most of the writes are
KILL_SHARES = {"train": 0.6, "evaluate": 0.2, "report": 0.2}


def plan(kills: int, rng: random.Random) -> dict[str, list[tuple[str, int]]]:
    """Each step's kills as (event, n): the events in turn, so that a soak of a few
    kills still hits every kind of write, n drawn at random, in the order the step
    makes those writes."""
    quota = {step: round(kills * share) for step, share in KILL_SHARES.items()}
    quota["train"] += kills - sum(quota.values())
    out: dict[str, list[tuple[str, int]]] = {}
    for step, targets in TARGETS.items():
        events = list(targets)
        kills = [(events[k % len(events)], rng.randint(1, targets[events[k % len(events)]]))
                 for k in range(quota[step])]  # fmt: skip
        # in the order the writes come (training's before its evaluation's): a kill in
        # the run's evaluation leaves no training write for a later kill to land in
        out[step] = sorted(kills, key=lambda kill: events.index(kill[0]))
    return out


def run_grid(
    root: Path, episodes: int, kills: dict[str, list[tuple[str, int]]], seeds: str = "0,1"
) -> tuple[list[str], dict[str, int]]:
    """Run the grid's steps, each until it exits 0; before that, one launch per planned
    kill of the step, which must die in its target write. Returns every kill target
    (``step event:n``, in order) and the hits the dying processes logged, per target."""
    log = root.parent / "kills.log"
    env = {**os.environ, "MPLBACKEND": "Agg", "RAMPBENCH_KILL_LOG": str(log)}
    env.pop("RAMPBENCH_KILL_AT", None)
    root.mkdir(parents=True, exist_ok=True)
    planned: list[str] = []
    hits: dict[str, int] = {}
    for step in _steps(episodes, seeds):
        for target in [*kills.get(step[0], []), None]:
            launch_env = dict(env)
            if target is not None:
                launch_env["RAMPBENCH_KILL_AT"] = f"{target[0]}:{target[1]}"
            before = log.read_text().split() if log.exists() else []
            proc = subprocess.run([sys.executable, "-c", GRID, *step], env=launch_env,
                                  cwd=root.parent, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)  # fmt: skip
            if target is None:  # the step's last launch: it must finish
                if proc.returncode != 0:
                    raise RuntimeError(f"{step[0]} exited {proc.returncode}: {proc.stderr[-400:]}")
                continue
            name = f"{step[0]} {target[0]}:{target[1]}"
            planned.append(name)
            logged = (log.read_text().split() if log.exists() else [])[len(before) :]
            hit = proc.returncode == -9 and logged == [f"{target[0]}:{target[1]}"]
            if not hit and proc.returncode != 0:
                raise RuntimeError(f"{step[0]} exited {proc.returncode}: {proc.stderr[-400:]}")
            hits[name] = hits.get(name, 0) + hit
    return planned, hits


def _rows(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [{k: v for k, v in r.items() if k not in WALL} for r in csv.DictReader(fh)]


def snapshot(root: Path) -> dict:
    """What must match: the rows, selections, summaries and tables of the grid."""
    out: dict = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.suffix == ".csv":
            out[rel] = _rows(path)
        elif path.name in ("selection.json",):
            out[rel] = path.read_text()
        elif path.name == "eval_summary.json":
            summary = json.loads(path.read_text())
            summary.pop("wall_time_s", None)
            out[rel] = summary
        elif path.suffix == ".md" and "runs.md" not in rel:  # runs.md quotes wall times
            out[rel] = path.read_text()
    return out


def soak(kills: int, seed: int, episodes: int = 4, seeds: str = "0,1") -> dict:
    """Returns {kills (each ``step event:n``), hits (per kill), identical, differing,
    temporaries, seconds}."""
    rng = random.Random(seed)
    with tempfile.TemporaryDirectory() as tmp:
        ref, killed = Path(tmp) / "reference" / "grid", Path(tmp) / "killed" / "grid"
        t0 = time.perf_counter()
        run_grid(ref, episodes, {}, seeds=seeds)
        planned, hits = run_grid(killed, episodes, plan(kills, rng), seeds=seeds)
        a, b = snapshot(ref), snapshot(killed)
        differing = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        for name in differing:  # show what differs, line by line
            pairs = zip(str(a.get(name)).splitlines(), str(b.get(name)).splitlines(), strict=False)
            for la, lb in pairs:
                if la != lb:
                    print(f"{name}:\n  uninterrupted: {la[:300]}\n  killed:        {lb[:300]}")
        temporaries = sorted(p.name for p in killed.rglob("*.tmp"))
        return {"kills": planned, "hits": hits, "identical": not differing,
                "differing": differing, "temporaries": temporaries,
                "seconds": round(time.perf_counter() - t0)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=16, help="per training seed")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    result = soak(args.kills, args.seed, args.episodes)
    planned = Counter(result["kills"])
    missed = [k for k, n in planned.items() if result["hits"].get(k, 0) < n]
    lines = [
        "## Kill in the writes (`benchmarks/kill_soak.py`)",
        "",
        f"{len(result['kills'])} SIGKILLs (seed {args.seed}), each in the middle of its"
        f" target write, across PER-HRL training ({args.episodes} episodes x 2 seeds,"
        " validation, checkpoints), evaluation and the report; resumed each time;"
        f" {result['seconds']} s",
        "",
        "| step | write (event:n) | kills planned | hits |",
        "|---|---|---|---|",
        *(
            f"| {k.split()[0]} | {k.split()[1]} | {n} | {result['hits'].get(k, 0)} |"
            for k, n in planned.items()
        ),
        "",
        f"- every kill landed in its write: **{not missed}**"
        + (f" (missed: {', '.join(missed)})" if missed else ""),
        f"- folders identical to an uninterrupted grid's: **{result['identical']}**"
        + (f" (differing: {', '.join(result['differing'])})" if result["differing"] else ""),
        f"- temporary files left: {len(result['temporaries'])}",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "a", encoding="utf-8") as fh:
            fh.write(text + "\n")
    sys.exit(0 if result["identical"] and not result["temporaries"] and not missed else 1)


if __name__ == "__main__":
    main()
