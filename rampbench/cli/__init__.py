"""The ``rampbench`` command line: thin — it parses, validates and calls the library.

Errors (unknown names, bad numbers, unknown or missing options, unreadable files) print
one line to stderr and exit with code 2; nothing existing is overwritten.

The package, by concern: :mod:`.app` (the app, its one-line errors and the shared
pieces), :mod:`.reporting` (``list``, ``report``), :mod:`.evaluating` (``evaluate``,
``render``, ``diagnose``), :mod:`.training` (``train``, ``ablate``, ``tune``,
``reproduce``), :mod:`.verifying` (``verify``, ``slim``). Importing it registers every
command.
"""

from __future__ import annotations

import sys

from rampbench.cli import evaluating, reporting, training, verifying  # noqa: F401  (register)
from rampbench.cli.app import app, err
from rampbench.cli.reporting import report, status
from rampbench.cli.training import reproduce, train

__all__ = ["app", "main", "report", "reproduce", "status", "train"]


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        err.print("interrupted")
        sys.exit(130)
