"""Kill anywhere, the short form of ``benchmarks/kill_soak.py``: five SIGKILLs at seeded
random moments across training, validation, checkpoints, evaluation and the report;
resumed each time, the folders equal an uninterrupted grid's, no temporary file left."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from kill_soak import soak  # noqa: E402


def test_five_kills_anywhere_leave_the_grid_as_if_uninterrupted():
    result = soak(kills=5, seed=1, episodes=3, seeds="0")  # one seed keeps it short
    assert len(result["kills"]) == 5
    assert result["identical"], result["differing"]
    assert result["temporaries"] == []
