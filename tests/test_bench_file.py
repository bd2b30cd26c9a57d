"""`make bench` puts what it measured into results/bench.md and leaves the rest."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from replace_section import STAMP, merge, stamp  # noqa: E402

OLD = """# Benchmarks

A hand-written note on the runs.

## Step rate (`a.py`)

old step table

## Replay (`b.py`)

old replay table
"""


def test_only_the_measured_sections_change_and_each_is_stamped():
    fresh = "## Replay (`b.py`)\n\nnew replay table\n\n## Floor (`c.py`)\n\nnew floor\n"
    line = "_Measured at commit abc1234 on 2026-12-18, a CPU, 2 cores._\n"
    merged = merge(OLD, fresh, line)
    assert "A hand-written note on the runs." in merged  # the preamble stays
    assert "old step table" in merged  # a section not measured stays
    assert "old replay table" not in merged and "new replay table" in merged
    assert merged.index("## Step rate") < merged.index("## Replay") < merged.index("## Floor")
    assert merged.count(STAMP) == 2  # the two measured sections
    again = merge(merged, fresh, line.replace("abc1234", "def5678"))
    assert again.count(STAMP) == 2 and "abc1234" not in again  # a new stamp replaces


def test_the_stamp_names_commit_date_and_machine():
    line = stamp(Path(__file__).resolve().parent)
    assert line.startswith(STAMP + "commit ") and " on 20" in line and "cores" in line
