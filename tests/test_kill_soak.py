"""Kill in the writes, the short form of ``benchmarks/kill_soak.py``: five SIGKILLs, each
triggered inside the write it targets (a checkpoint, a training row, a JSON file, an
evaluation row, a report file); resumed each time, the folders equal an uninterrupted
grid's and no temporary file is left."""

import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from kill_soak import plan, soak  # noqa: E402


def test_the_plan_covers_every_kind_of_write_in_turn():
    import random

    kills = plan(5, random.Random(1))
    assert [e for e, _ in kills["train"]] == ["checkpoint", "training_row", "json"]
    assert [e for e, _ in kills["evaluate"]] == ["evaluation_row"]
    assert [e for e, _ in kills["report"]] == ["report_file"]


def test_five_kills_in_the_writes_leave_the_grid_as_if_uninterrupted():
    result = soak(kills=5, seed=1, episodes=3, seeds="0")  # one seed keeps it short
    assert len(result["kills"]) == 5
    assert result["hits"] == Counter(result["kills"]), result["hits"]  # every kill landed
    assert result["identical"], result["differing"]
    assert result["temporaries"] == []
