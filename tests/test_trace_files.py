"""Trace tables on disk: compressed, the same bytes for the same trace, read back as written."""

import gzip

import numpy as np

from rampbench import trace_files


def test_a_table_reads_back_and_its_bytes_do_not_depend_on_when_it_was_written(tmp_path):
    table = {"t": np.array([0.0, 0.1]), "vid": [3, 4], "x": np.array([1.23456, -2.0])}
    first = trace_files.table_path(tmp_path / "a" / "seed7", "ego")
    second = trace_files.table_path(tmp_path / "b" / "seed7", "ego")
    for path in (first, second):
        path.parent.mkdir()
        trace_files.write_table(path, table)
    assert first.name == "seed7_ego.csv.gz"
    assert first.read_bytes() == second.read_bytes()  # no timestamp, no file name inside
    assert gzip.decompress(first.read_bytes()).decode() == (
        "t,vid,x\r\n0.0000,3,1.2346\r\n0.1000,4,-2.0000\r\n"
    )
    assert trace_files.read_table(first) == [
        {"t": 0.0, "vid": 3.0, "x": 1.2346},
        {"t": 0.1, "vid": 4.0, "x": -2.0},
    ]
    assert not list(first.parent.glob("*.tmp"))


def test_plain_tables_of_older_runs_are_found_and_read(tmp_path):
    (tmp_path / "seed5_ego.csv").write_text("t,x\n0.0,1.5\n")
    (tmp_path / "seed5_others.csv").write_text("t,vid\n0.0,2\n")
    trace_files.write_table(trace_files.table_path(tmp_path / "seed6", "ego"), {"t": [0.5]})
    found = trace_files.ego_tables(tmp_path)
    assert [p.name for p in found] == ["seed5_ego.csv", "seed6_ego.csv.gz"]
    assert [trace_files.seed_of(p) for p in found] == [5, 6]
    others = trace_files.sibling(found[0], "others")
    assert trace_files.read_table(others) == [{"t": 0.0, "vid": 2.0}]
