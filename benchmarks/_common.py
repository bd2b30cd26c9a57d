"""What every benchmark shares: spread formatting and appending its section to a file."""

from __future__ import annotations

import statistics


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
