"""Kill anywhere: SIGKILL a small grid at seeded random moments, resume each time, and
compare the result with an uninterrupted grid's.

The grid: ``rampbench train`` of PER-HRL (two seeds, smoke budget with validation) and
its evaluation, an evaluation of one run under another condition (low density), then
``rampbench report`` — the kills are shared out over the three (``KILL_SHARES``), each
at 1-10 s into a launch, so training, validation, checkpoint writing, evaluation and
report writing all get killed somewhere. Compared at the end: every
episode and evaluation CSV (but wall-time columns), ``selection.json``, the evaluation
summaries (but wall time), the report's tables (byte for byte), and that no temporary
file is left.

    python benchmarks/kill_soak.py [--kills 20] [--seed 0] [--episodes 16] [--out FILE]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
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


# how a soak's kills are shared out: most where most of the work is
KILL_SHARES = {"train": 0.6, "evaluate": 0.2, "report": 0.2}


def run_grid(
    root: Path,
    episodes: int,
    kills: int,
    rng: random.Random,
    durations: dict | None = None,
    seeds: str = "0,1",
) -> tuple[list[str], dict[str, float]]:
    """Run the grid's steps, each until it exits 0, killing launches at random moments
    (from 1 s to 80 % of the step's uninterrupted duration, ``durations``, at most 10 s)
    until each step's share of ``kills`` is done. Returns the step of each kill and how
    long each step's last launch took."""
    done: list[str] = []
    took: dict[str, float] = {}
    env = {**os.environ, "MPLBACKEND": "Agg"}
    root.mkdir(parents=True, exist_ok=True)
    steps = _steps(episodes, seeds)
    quota = {s[0]: round(kills * KILL_SHARES[s[0]]) for s in steps}
    quota[steps[0][0]] += kills - sum(quota.values())
    for step in steps:
        while True:
            proc = subprocess.Popen([sys.executable, "-c", GRID, *step], env=env,
                                    cwd=root.parent, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
            left = quota[step[0]] - done.count(step[0])
            latest = min(10.0, 0.8 * (durations or {}).get(step[0], 10.0))
            t_launch = time.perf_counter()
            try:
                proc.wait(timeout=rng.uniform(1.0, max(1.5, latest)) if left > 0 else None)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                done.append(step[0])
                continue
            err = proc.stderr.read().decode() if proc.stderr else ""
            if proc.returncode != 0:
                raise RuntimeError(f"{step[0]} exited {proc.returncode}: {err[-400:]}")
            took[step[0]] = time.perf_counter() - t_launch
            break
    return done, took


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
    """Returns {kills (the step of each), identical, differing, temporaries, seconds}."""
    rng = random.Random(seed)
    with tempfile.TemporaryDirectory() as tmp:
        ref, killed = Path(tmp) / "reference" / "grid", Path(tmp) / "killed" / "grid"
        t0 = time.perf_counter()
        _, durations = run_grid(ref, episodes, 0, rng, seeds=seeds)
        done, _ = run_grid(killed, episodes, kills, rng, durations, seeds=seeds)
        a, b = snapshot(ref), snapshot(killed)
        differing = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        for name in differing:  # show what differs, line by line
            pairs = zip(str(a.get(name)).splitlines(), str(b.get(name)).splitlines(), strict=False)
            for la, lb in pairs:
                if la != lb:
                    print(f"{name}:\n  uninterrupted: {la[:300]}\n  killed:        {lb[:300]}")
        temporaries = sorted(p.name for p in killed.rglob("*.tmp"))
        return {"kills": done, "identical": not differing, "differing": differing,
                "temporaries": temporaries, "seconds": round(time.perf_counter() - t0)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=16, help="per training seed")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    result = soak(args.kills, args.seed, args.episodes)
    where = {step: result["kills"].count(step) for step in dict.fromkeys(result["kills"])}
    lines = [
        "## Kill anywhere (`benchmarks/kill_soak.py`)",
        "",
        f"{len(result['kills'])} SIGKILLs at seeded random moments (seed {args.seed}) across"
        f" PER-HRL training ({args.episodes} episodes x 2 seeds, validation, checkpoints),"
        f" evaluation and the report ({where}); resumed each time; {result['seconds']} s",
        "",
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
    sys.exit(0 if result["identical"] and not result["temporaries"] else 1)


if __name__ == "__main__":
    main()
