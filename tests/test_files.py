"""The one file writer (rampbench.files): atomic, JSON with NaN as null, and the kill
points the kill soak aims at; every committed JSON file is JSON."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rampbench.files import (
    compress_rows,
    json_text,
    jsonable,
    mark_finished,
    mark_unfinished,
    read_csv_rows,
    row_cell,
    rows_file,
    same_cell,
    write_bytes,
    write_json,
)

ROOT = Path(__file__).resolve().parent.parent


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_json_holds_no_nan_at_any_depth():
    data = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": (np.float64("nan"), 2),
            "e": np.int64(3), "f": Path("x/y")}  # fmt: skip
    assert _strict(json_text(data)) == {"a": None, "b": [1.0, None, {"c": None}],
                                        "d": [None, 2], "e": 3, "f": "x/y"}  # fmt: skip
    assert jsonable(1.5) == 1.5


def test_a_row_cell_keeps_four_significant_digits():
    assert row_cell(455.108663) == "455.1" and row_cell(16.558856) == "16.56"
    assert row_cell(0.998417) == "0.9984" and row_cell(np.float32(0.25)) == "0.25"
    assert row_cell(1.0) == "1.0" and row_cell(-11.678891) == "-11.68"  # floats stay floats
    assert row_cell(1.23456e-05) == "1.235e-05" and row_cell(123456.7) == "123500.0"
    assert row_cell(math.nan) == "nan" and row_cell(np.float64("nan")) == "nan"
    assert row_cell(7) == 7 and row_cell("success") == "success"  # not floats: as they are


def test_a_cell_written_with_six_decimals_is_the_same_value_as_its_four_digit_form():
    """Rows written before the four-digit rule kept six decimals; verify compares a
    retraining's rows (four digits) with them value by value."""
    for value in (455.108663, 16.558856, 0.998417, -11.678891, 0.000123, 12345.678901):
        assert same_cell(repr(round(value, 6)), row_cell(value))
    assert same_cell("success", "success") and same_cell("nan", "nan") and same_cell("", "")
    assert not same_cell("455.108663", "455.3")  # two units of the fourth digit away
    assert not same_cell("16.558856", "16.6")  # a three-digit rounding is not close enough
    assert not same_cell("16.56", "16.58")
    assert not same_cell("1.0", "0.0") and not same_cell("success", "collision")
    assert not same_cell("nan", "1.0") and not same_cell("inf", "inf0")


def test_rows_are_read_plain_xz_or_gzip_and_compressed_the_same_each_time(tmp_path):
    import gzip

    text = "episode,reward\n0,1.5\n1,nan\n"
    rows = [{"episode": "0", "reward": "1.5"}, {"episode": "1", "reward": "nan"}]
    plain = tmp_path / "a" / "eval_episodes.csv"
    plain.parent.mkdir()
    plain.write_text(text)
    assert rows_file(plain) == plain and read_csv_rows(plain) == rows
    assert compress_rows(plain) and not plain.exists()
    packed = plain.with_name("eval_episodes.csv.xz")
    assert rows_file(plain) == packed and read_csv_rows(plain) == rows
    again = tmp_path / "b" / "eval_episodes.csv"
    again.parent.mkdir()
    again.write_text(text)
    compress_rows(again)
    assert again.with_name("eval_episodes.csv.xz").read_bytes() == packed.read_bytes()
    old = tmp_path / "c" / "eval_episodes.csv"  # a row file slimmed before xz
    old.parent.mkdir()
    old.with_name("eval_episodes.csv.gz").write_bytes(gzip.compress(text.encode(), mtime=0))
    assert read_csv_rows(old) == rows and not compress_rows(old)  # kept as it is
    assert read_csv_rows(tmp_path / "none.csv") == [] and rows_file(tmp_path / "none.csv") is None


def test_a_summary_with_an_undefined_mean_is_written_as_null(tmp_path):
    """The defect: eval_summary.json of an evaluation without a success held a bare NaN
    for time_to_goal_s (json.dumps writes NaN, which no strict reader takes)."""
    from rampbench.agents.reference import RandomMethod
    from rampbench.config import EnvSettings, EvalSettings
    from rampbench.evaluation import evaluate, make_env

    env = make_env(EnvSettings(scenario="cut-in"), "hierarchical")
    agent = RandomMethod(env.observation_space, env.action_space, seed=0)
    settings = EvalSettings(method="random", env=EnvSettings(scenario="cut-in"), episodes=1)
    _, summary = evaluate(agent, settings)
    summary["time_to_goal_s"] = math.nan  # as when no episode reached the goal
    write_json(tmp_path / "eval_summary.json", summary)
    assert _strict((tmp_path / "eval_summary.json").read_text())["time_to_goal_s"] is None


def test_every_committed_json_file_is_json():
    bad = []
    for path in sorted((ROOT / "results").rglob("*.json")):
        try:
            _strict(path.read_text(encoding="utf-8"))
        except ValueError as exc:
            bad.append(f"{path.relative_to(ROOT)}: {exc}")
    assert not bad, bad[:5]


def test_a_failed_write_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "f.txt"
    target.write_text("old")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OSError):
        write_bytes(target, b"new")
    assert target.read_text() == "old" and not (tmp_path / "f.txt.tmp").exists()


def test_a_kill_point_dies_in_the_middle_of_its_nth_write(tmp_path):
    """RAMPBENCH_KILL_AT=json:2: the first write completes, the second dies with half
    its bytes under the temporary name, and the hit is logged."""
    code = (
        "from pathlib import Path\nfrom rampbench.files import write_json\nfor k in range(3):\n"
        "    write_json(Path(f'f{k}.json'), {'k': k, 'pad': 'x' * 100})\n"
    )
    log = tmp_path / "kills.log"
    env = {**os.environ, "RAMPBENCH_KILL_AT": "json:2", "RAMPBENCH_KILL_LOG": str(log)}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env)
    assert done.returncode == -9
    assert log.read_text() == "json:2\n"
    assert (tmp_path / "f0.json").exists() and not (tmp_path / "f1.json").exists()
    partial = (tmp_path / "f1.json.tmp").read_text()
    assert 0 < len(partial) < len(json_text({"k": 1, "pad": "x" * 100}))
    assert not (tmp_path / "f2.json").exists()


def test_the_unfinished_mark_goes_at_the_end_and_a_users_own_gitignore_stays(tmp_path):
    job = tmp_path / "job"
    mark_unfinished(job)
    assert (job / ".gitignore").read_text().splitlines()[-1] == "*"
    mark_unfinished(job)  # a resume marks again: the same one mark
    mark_finished(job)
    assert list(job.iterdir()) == []
    own = tmp_path / "repo"
    own.mkdir()
    (own / ".gitignore").write_text("*.pyc\n")
    mark_unfinished(own)  # e.g. `rampbench evaluate --out .` at a repository's root
    mark_finished(own)
    assert (own / ".gitignore").read_text() == "*.pyc\n"
