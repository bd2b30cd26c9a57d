"""What every benchmark shares: spread formatting and appending its section to a file."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def reference_method(methods: list[str]) -> str:
    """The method the others' learning cost is set against: PER-HRL when measured."""
    return "per-hrl" if "per-hrl" in methods else methods[0]


def spread(values: list[float], digits: int = 1) -> str:
    """``median (min-max)`` of repeated measurements."""
    med, lo, hi = statistics.median(values), min(values), max(values)
    return f"{med:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})"


def emit(lines: list[str], out: str | None) -> None:
    """Print a Markdown section and append it to ``out`` when given."""
    text = "\n".join(lines) + "\n"
    print(text)
    if out:
        with open(out, "a", encoding="utf-8") as fh:
            fh.write(text + "\n")


def time_it(fn: Callable[[], object], repeats: int, inner: int) -> list[float]:
    """µs per call of ``fn``: ``repeats`` timings of ``inner`` calls each."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        out.append((time.perf_counter() - t0) / inner * 1e6)
    return out


# The simulation paths a benchmark compares (environment config overrides):
# compiled: the default, the numba traffic core and the batched Kalman filters;
# objects: the fast path before the core (highway-env objects with rampbench's cheaper
#   lane lookup, neighbour search and collision pre-check; one filterpy filter per track);
# stock: highway-env's own objects and methods throughout, filterpy filters.
PATHS: dict[str, dict] = {
    "compiled": {},
    "objects": {"traffic_core": "objects", "sensing": {"filter": "filterpy"}},
    "stock": {"fast": False, "sensing": {"filter": "filterpy"}},
}
