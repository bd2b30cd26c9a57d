"""Every file rampbench writes goes through here: whole files atomically (a temporary
name, then ``os.replace``), JSON with NaN and infinities as ``null`` (bare ``NaN`` is not
JSON), and the kill points the kill soak aims at.

Kill points. A write can be interrupted anywhere; the soak (``benchmarks/kill_soak.py``)
proves that a resumed run ends as an uninterrupted one would, and it must land its kills
*inside* the writes, not during imports. ``RAMPBENCH_KILL_AT="event:n[,event:n...]"``
makes the process SIGKILL itself in the middle of the n-th write of ``event`` (half the
bytes on disk, under the temporary name), after appending ``event:n`` to the file named
by ``RAMPBENCH_KILL_LOG``, so that the soak can count its hits. Unset (always, outside the
soak), a kill point is one dictionary lookup.

Events: ``checkpoint`` (a training checkpoint), ``training_row`` and ``evaluation_row`` (a
row of ``train_episodes.csv`` or ``validation.csv`` / ``eval_episodes.csv``), ``json``
(config, selection, summaries),
``report_file`` (a table or figure of the report), ``file`` (anything else).
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import io
import json
import lzma
import math
import os
import signal
from pathlib import Path
from typing import IO, Any

import numpy as np

KILL_AT_ENV, KILL_LOG_ENV = "RAMPBENCH_KILL_AT", "RAMPBENCH_KILL_LOG"


def _kill_targets() -> dict[str, int]:
    targets: dict[str, int] = {}
    for item in filter(None, os.environ.get(KILL_AT_ENV, "").split(",")):
        event, _, n = item.partition(":")
        targets[event.strip()] = int(n or 1)
    return targets


_TARGETS = _kill_targets()
_COUNTS: dict[str, int] = {}


def kill_point(event: str, fh: IO | None = None) -> None:
    """Die here (SIGKILL) if this is the write of ``event`` that ``RAMPBENCH_KILL_AT``
    names; ``fh`` is flushed first, so that the partial write is really on disk."""
    if event not in _TARGETS:
        return
    _COUNTS[event] = _COUNTS.get(event, 0) + 1
    if _COUNTS[event] != _TARGETS[event]:
        return
    if fh is not None:
        fh.flush()
    log = os.environ.get(KILL_LOG_ENV)
    if log:
        with open(log, "a", encoding="utf-8") as out:
            out.write(f"{event}:{_COUNTS[event]}\n")
    os.kill(os.getpid(), signal.SIGKILL)


def append_row(fh: IO[str], line: str, event: str) -> None:
    """Append one CSV row (its whole text) to an open file and flush it; a kill point of
    ``event`` sits half-way, so a kill there leaves a row cut short, as a real one can."""
    fh.write(line[: len(line) // 2])
    kill_point(event, fh)
    fh.write(line[len(line) // 2 :])
    fh.flush()


def temporary(path: Path) -> Path:
    """The name a file has while it is written (never a real name: resumes delete it)."""
    return path.with_name(path.name + ".tmp")


def write_bytes(path: Path, data: bytes | memoryview, event: str = "file") -> None:
    """Write ``data`` to ``path`` atomically; a failed or killed write leaves ``path`` as
    it was (and a ``.tmp`` that the next start of the same job removes)."""
    path = Path(path)
    tmp = temporary(path)
    view = memoryview(data)
    half = len(view) // 2
    try:
        with open(tmp, "wb") as fh:
            fh.write(view[:half])
            kill_point(event, fh)
            fh.write(view[half:])
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str, event: str = "file") -> None:
    """``write_bytes`` of UTF-8 text."""
    write_bytes(path, text.encode("utf-8"), event)


# -- unfinished work is invisible to git ---------------------------------------------------
# A job's folder holds a ``.gitignore`` of ``*`` from its start until it completes (as
# pytest's cache folder does), so that a results root in a git checkout shows only what
# has finished: a grid stopped at a session's end leaves its unfinished runs resumable
# where they are, and ``git status`` / ``git add results/`` see none of them.
UNFINISHED_MARK = ".gitignore"
_UNFINISHED_TEXT = "# rampbench: an unfinished job; git ignores this folder until it completes\n*\n"


def mark_unfinished(folder: Path) -> None:
    """Hide ``folder`` from git until :func:`mark_finished` (a ``.gitignore`` of the
    user's own there, e.g. ``--out`` at a repository's root, is left as it is)."""
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / UNFINISHED_MARK).exists():
        write_text(folder / UNFINISHED_MARK, _UNFINISHED_TEXT)


def marked_unfinished(folder: Path) -> bool:
    """Whether ``folder`` holds a job that has not completed (its mark is there)."""
    try:
        return (folder / UNFINISHED_MARK).read_text(encoding="utf-8") == _UNFINISHED_TEXT
    except (FileNotFoundError, UnicodeDecodeError):
        return False


def mark_finished(folder: Path) -> None:
    """``folder``'s job is complete: git sees it again (only our own mark goes)."""
    if marked_unfinished(folder):
        (folder / UNFINISHED_MARK).unlink(missing_ok=True)


def jsonable(value: Any) -> Any:
    """``value`` with every float that JSON cannot hold (NaN, ±inf) as None, tuples as
    lists and paths as strings, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return jsonable(value.item())
    return value


def json_text(data: Any, sort_keys: bool = False) -> str:
    """The text rampbench writes for ``data``: indented, NaN as null, a final newline."""
    text = json.dumps(jsonable(data), indent=2, sort_keys=sort_keys, allow_nan=False, default=str)
    return text + "\n"


def write_json(path: Path, data: Any, sort_keys: bool = False, event: str = "json") -> None:
    """Write ``data`` as JSON, atomically (:func:`json_text`)."""
    write_text(path, json_text(data, sort_keys), event)


def file_sha256(path: Path) -> str:
    """The hex sha256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- row cells ---------------------------------------------------------------------------
# Rows keep four significant digits: 455.1 m, 67.56 km/h, 16.56 s, 0.9984. That is
# below what any table, interval or figure resolves (0.1 point, 0.1 km/h: a mean of 200
# episodes moves by at most 0.005 km/h) and keeps a 170-run results root inside its size
# budget (docs/results.md, "Size"). Rows written before this rule kept six
# decimals; every reader takes both.
ROW_DIGITS = 4


def row_cell(value: Any) -> Any:
    """A value as a row of ``train_episodes.csv`` / ``validation.csv`` /
    ``eval_episodes.csv`` holds it: a float to :data:`ROW_DIGITS` significant digits
    (shortest form, ``1.0`` stays ``1.0``), NaN as ``nan``; anything else as it is."""
    if isinstance(value, float | np.floating):
        value = float(value)
        return "nan" if math.isnan(value) else repr(float(f"{value:.{ROW_DIGITS}g}"))
    return value


def same_cell(recorded: str, again: str) -> bool:
    """Whether two cells of a row hold the same value: the same text, or two numbers
    within one unit of the :data:`ROW_DIGITS`-th significant digit (a row written before
    the rule, with six decimals, against the same value written now)."""
    if recorded == again:
        return True
    try:
        a, b = float(recorded), float(again)
    except ValueError:
        return False
    if not (math.isfinite(a) and math.isfinite(b)):
        return False
    scale = max(abs(a), abs(b))
    unit = 10 ** (math.floor(math.log10(scale)) - (ROW_DIGITS - 1)) if scale else 0.0
    return abs(a - b) <= unit


# -- rows kept compressed -----------------------------------------------------------------
# A finished run's or evaluation's rows are kept xz-compressed (``rampbench slim``: a
# results root of 170 runs, each with 1 500 training rows and 2 000 evaluation rows,
# would not stay small otherwise; xz keeps them 18 % smaller than gzip did). Rows
# compressed before, with gzip, stay as they were (rewriting them would add to the
# repository's history, not take from it); every reader takes all three forms.
PACKED = (".xz", ".gz")


def rows_file(path: Path) -> Path | None:
    """The file holding the rows of ``path`` (a ``.csv``): itself, or its ``.csv.xz``
    or ``.csv.gz`` twin; None when none exists."""
    for candidate in (path, *(path.with_name(path.name + ext) for ext in PACKED)):
        if candidate.exists():
            return candidate
    return None


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    """The rows of ``path`` (or of its compressed twin), as ``csv.DictReader`` gives
    them; no rows when none exists."""
    found = rows_file(path)
    if found is None:
        return []
    if found.suffix == ".xz":
        text = lzma.decompress(found.read_bytes()).decode("utf-8")
    elif found.suffix == ".gz":
        text = gzip.decompress(found.read_bytes()).decode("utf-8")
    else:
        text = found.read_text(encoding="utf-8")
    return list(csv.DictReader(io.StringIO(text, newline="")))


def compress_rows(path: Path) -> bool:
    """Replace ``path`` by ``path.xz`` (the same bytes; xz holds no name or time, so the
    same rows give the same file); False when there is no ``path``."""
    if not path.exists():
        return False
    packed = lzma.compress(path.read_bytes(), format=lzma.FORMAT_XZ,
                           preset=9 | lzma.PRESET_EXTREME)  # fmt: skip
    write_bytes(path.with_name(path.name + ".xz"), packed)
    path.unlink()
    return True
