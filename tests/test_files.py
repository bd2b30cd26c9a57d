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
    json_text,
    jsonable,
    mark_finished,
    mark_unfinished,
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
