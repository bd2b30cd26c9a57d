"""Trace tables on disk: one gzip-compressed CSV per table (ego, others, counterfactual).

Compressed because traces are most of a run folder's bytes (gzip takes the committed
ones to about a fifth); written with a zero gzip timestamp and no file name, so the
same trace gives the same bytes on every machine. Plain ``.csv`` tables,
which runs before the compression wrote, are read too.
"""

from __future__ import annotations

import csv
import gzip
import io
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from rampbench.files import write_bytes

EXT = ".csv.gz"


def table_path(stem: Path, table: str) -> Path:
    """Where trace ``stem`` (``traces/seed10000``) keeps its ``table`` (``ego`` ...)."""
    return stem.with_name(f"{stem.name}_{table}{EXT}")


def write_table(path: Path, table: Mapping[str, Iterable]) -> None:
    """Columns of equal length as a compressed CSV (floats to 4 decimals), atomically."""
    keys = list(table)
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(keys)
    for r in zip(*(table[k] for k in keys), strict=True):
        w.writerow([f"{x:.4f}" if isinstance(x, float | np.floating) else x for x in r])
    packed = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=packed, mtime=0) as gz:
        gz.write(text.getvalue().encode("utf-8"))
    write_bytes(path, packed.getbuffer())


def read_table(path: Path) -> list[dict[str, float]]:
    """A trace table's rows as floats (compressed or, from older runs, plain CSV)."""
    opener = gzip.open if path.name.endswith(".gz") else open
    with opener(path, "rt", newline="", encoding="utf-8") as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def ego_tables(directory: Path) -> list[Path]:
    """The ego tables of the traces in ``directory``, in file-name order."""
    found = [*directory.glob(f"seed*_ego{EXT}"), *directory.glob("seed*_ego.csv")]
    return sorted(found)


def sibling(ego_table: Path, table: str) -> Path:
    """The ``table`` of the same trace as ``ego_table``, in the same format."""
    return ego_table.with_name(ego_table.name.replace("_ego", f"_{table}", 1))


def seed_of(table: Path) -> int:
    """The episode seed a trace table belongs to (``seed10000_ego.csv.gz`` -> 10000)."""
    return int(table.name.split("_", 1)[0].removeprefix("seed"))
