"""First-call cost of the compiled kernels: compiled anew vs loaded from numba's cache.

Each measurement is a fresh Python process that builds a cut-in environment, plays its
first decisions and computes PER-HRL's safety-field features of the last observation
(every kernel runs at least once): with an empty cache directory
(``NUMBA_CACHE_DIR``: what the first process on a node pays), then again with that
directory filled (what every later process pays: a test run, a grid worker, a Ray worker
on the same node), against the object fast path, which compiles nothing.

    python benchmarks/compile_time.py [--repeats 3] [--out results/bench.md]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

from _common import emit, spread  # benchmarks run as scripts: python benchmarks/NAME.py

PROBE = """
import time
t0 = time.perf_counter()
from rampbench.scenarios import make
from rampbench.traffic import kernels as traffic_core
from rampbench.features import field_kernel, safety_field
env = make("cut-in", {PATHS})
env.reset(seed=0)
for _ in range(4):
    obs, *_ = env.step(1)
safety_field.field_values(obs, compiled={COMPILED})
hits = len(traffic_core.act.stats.cache_hits) + len(field_kernel.field_values.stats.cache_hits)
print(time.perf_counter() - t0, hits)
"""


def first_decisions(config: str, cache_dir: str, compiled: bool = True) -> tuple[float, int]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    code = PROBE.replace("{PATHS}", config).replace("{COMPILED}", str(compiled))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
    )
    seconds, hits = out.stdout.split()
    return float(seconds), int(hits)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    cold, warm, objects, hits = [], [], [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(first_decisions("{}", cache)[0])
            seconds, hit = first_decisions("{}", cache)
            warm.append(seconds)
            hits.append(hit)
            objects.append(  # the field features by their numpy formulas there
                first_decisions('{"traffic_core": "objects", "sensing": {"filter": "filterpy"}}',
                                cache, compiled=False)[0]
            )  # fmt: skip
    lines = [
        "## First-call cost of the compiled kernels (`benchmarks/compile_time.py`)",
        "",
        "a fresh process: import, build cut-in, reset, 4 decisions, PER-HRL's safety-field"
        f" features of the last observation; s, median (min-max) of {args.repeats}",
        "",
        "| path | seconds | |",
        "|---|---|---|",
        f"| compiled, empty cache (compiles and writes it) | {spread(cold, 2)} | |",
        f"| compiled, cache filled by an earlier process | {spread(warm, 2)} |"
        f" kernels loaded from the cache: {min(hits)}+ hits, no recompilation |",
        f"| object fast path (nothing to compile) | {spread(objects, 2)} | |",
        "",
        "The cache is numba's on-disk one (`cache=True`): next to the sources"
        " (`__pycache__`), or in `NUMBA_CACHE_DIR` when set, shared by every process that"
        " imports the same installed rampbench.",
        "",
    ]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
