"""Where a run keeps its resume state until it is selected.

``checkpoint.pt`` (everything a resume needs; a PER-HRL checkpoint holds its replay
buffer, some 470 MB) and ``best_policy.pt`` (the best validated weights so far) live
outside the run folder, under ``$RAMPBENCH_RESUME_DIR`` (by default the user's cache)
followed by the run folder's absolute path: a results root under way holds only what
its readers need, and a run's state is found again wherever the process starts.
:mod:`rampbench.training` writes and reads it, the Ray backend ships it with a folder,
``rampbench slim`` deletes what is left.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

RESUME_DIR_ENV = "RAMPBENCH_RESUME_DIR"


def resume_base() -> Path:
    """``$RAMPBENCH_RESUME_DIR``, by default ``~/.cache/rampbench/resume``."""
    base = os.environ.get(RESUME_DIR_ENV) or (
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rampbench" / "resume"
    )
    return Path(base).expanduser().resolve()


def resume_folder(out: Path) -> Path:
    """Where the run in ``out`` keeps its resume state until it is selected: the
    :func:`resume_base` followed by the run folder's absolute path, so that a results
    root holds only what its readers need while a grid is under way (a run folder moved
    elsewhere before it is selected restarts its training)."""
    run = out.resolve()
    return resume_base() / run.relative_to(run.anchor)


def drop_resume_state(out: Path) -> bool:
    """Delete the resume state of the run in ``out`` (and the folders it leaves empty);
    whether it had any."""
    folder, base = resume_folder(out), resume_base()
    had = folder.exists()
    shutil.rmtree(folder, ignore_errors=True)
    parent = folder.parent
    while (
        parent != base and base in parent.parents and parent.is_dir() and not any(parent.iterdir())
    ):
        parent.rmdir()
        parent = parent.parent
    return had
