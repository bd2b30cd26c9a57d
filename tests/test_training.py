"""Training loop: run folder, resume after SIGKILL equals an uninterrupted run."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from rampbench.config import EnvSettings
from rampbench.resume_state import resume_folder
from rampbench.training import WALL_COLUMNS, TrainingError, load_run, train

TINY = {"learning_starts": 16, "batch_size": 8, "buffer_size": 2000, "train_every": 1,
        "target_update": 5, "hidden": 16, "gat_dim": 8}  # fmt: skip
EPISODES = 6


def _train_script(out):
    return (
        "from pathlib import Path\n"
        "from rampbench.config import EnvSettings\n"
        "from rampbench.training import train\n"
        f"train('per-hrl', EnvSettings(scenario='cut-in'), Path({str(out)!r}), seed=3,"
        f" episodes={EPISODES}, checkpoint_every=2, method_config={TINY!r}, resume=True,"
        " validate_every=3, validate_episodes=1)\n"
    )


def _rows(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in csv.DictReader(fh)]


def test_run_folder_contract(tmp_path):
    out = tmp_path / "run"
    train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=1, episodes=2,
          checkpoint_every=1, method_config=TINY)  # fmt: skip
    for name in (
        "config.json",
        "train_episodes.csv",
        "policy.pt",
        "last_policy.pt",
        "selection.json",
    ):
        assert (out / name).exists(), name
    # resume state lives outside the run folder, and a selected run keeps none
    assert not (out / "checkpoint.pt").exists() and not resume_folder(out).exists()
    assert not (out / "DONE").exists()  # trained, not evaluated: not complete (runs.py)
    config = json.loads((out / "config.json").read_text())
    assert config["versions"]["highway-env"] == "1.12.1"
    assert config["versions"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert config["env_id"] == "rampbench/CutIn-v0" and config["method"] == "per-hrl"
    rows = _rows(out / "train_episodes.csv")
    assert [r["episode"] for r in rows] == ["0", "1"]
    assert all(int(r["seed"]) < 10_000 for r in rows)  # never an evaluation seed
    agent, _ = load_run(out)
    assert agent.name == "per-hrl"
    with pytest.raises(TrainingError):  # unfinished-run guard: a fresh run refuses old state
        (out / "selection.json").unlink()
        train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=1, episodes=2,
              method_config=TINY)  # fmt: skip


def test_sigkill_then_resume_equals_uninterrupted(tmp_path):
    reference = tmp_path / "reference"
    train("per-hrl", EnvSettings(scenario="cut-in"), reference, seed=3, episodes=EPISODES,
          checkpoint_every=2, method_config=TINY, validate_every=3,
          validate_episodes=1)  # fmt: skip

    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", _train_script(killed)])
    csv_path = killed / "train_episodes.csv"
    deadline = time.time() + 240
    while time.time() < deadline:  # kill after the 2nd checkpoint, mid-episode 5
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 5:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "selection.json").exists()
    subprocess.run([sys.executable, "-c", _train_script(killed)], check=True, timeout=300)
    assert (killed / "selection.json").exists()
    resumes = json.loads((killed / "config.json").read_text())["resumes"]
    assert len(resumes) == 1 and resumes[0]["episode"] in (2, 4) and resumes[0]["git_commit"]
    assert "resumes" not in json.loads((reference / "config.json").read_text())
    assert _rows(csv_path) == _rows(reference / "train_episodes.csv")
    assert _rows(killed / "validation.csv") == _rows(reference / "validation.csv")
    assert [r["episode"] for r in _rows(killed / "validation.csv")] == ["3", "6"]
    assert (killed / "selection.json").read_text() == (reference / "selection.json").read_text()
    for name in ("policy.pt", "last_policy.pt"):
        a, b = torch.load(killed / name), torch.load(reference / name)
        for key in a["net"]:
            torch.testing.assert_close(a["net"][key], b["net"][key])


def test_policy_is_the_best_validated(tmp_path, monkeypatch):
    """policy.pt holds the weights of the best validation, whichever episode that is,
    and the last weights when nothing validates."""
    from rampbench.agents.per_hrl import PERHRL

    saved: list[tuple[str, dict]] = []  # every save of the run, in order: (name, weights)
    original = PERHRL.save

    def spy(self, path):
        original(self, path)
        saved.append((Path(path).name, torch.load(path)))

    monkeypatch.setattr(PERHRL, "save", spy)
    out = tmp_path / "run"
    train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=2, episodes=4,
          checkpoint_every=2, method_config=TINY, validate_every=2,
          validate_episodes=2)  # fmt: skip
    with open(out / "validation.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["episode"] for r in rows] == ["2", "4"]
    selection = json.loads((out / "selection.json").read_text())
    key = [(float(r["success_rate"]), float(r["mean_return"])) for r in rows]
    assert selection["episode"] == int(rows[key.index(max(key))]["episode"])
    assert not (resume_folder(out) / "best_policy.pt").exists()  # folded into policy.pt
    best = [w for name, w in saved if name == "best_policy.pt.tmp"][-1]  # the last improvement
    policy, last = torch.load(out / "policy.pt"), torch.load(out / "last_policy.pt")
    assert all(torch.equal(policy["net"][k], best["net"][k]) for k in policy["net"])
    if selection["episode"] != 4:  # an earlier episode: not the last weights
        assert any(not torch.equal(policy["net"][k], last["net"][k]) for k in policy["net"])

    unvalidated = tmp_path / "unvalidated"
    train("per-hrl", EnvSettings(scenario="cut-in"), unvalidated, seed=2, episodes=2,
          checkpoint_every=2, method_config=TINY)  # fmt: skip
    assert json.loads((unvalidated / "selection.json").read_text())["policy"] == "last"
    policy, last = (torch.load(unvalidated / n) for n in ("policy.pt", "last_policy.pt"))
    assert all(torch.equal(policy["net"][k], last["net"][k]) for k in policy["net"])


@pytest.mark.parametrize(
    ("method", "config"),
    [
        ("per-hrl", TINY),
        ("robust-hrl", {"learning_starts": 16, "batch_size": 8, "train_every": 1}),
        ("d3qn-ddpg", {"learning_starts": 16, "batch_size": 8}),
        ("hids-drl", {"learning_starts": 16, "batch_size": 8}),
    ],
)
def test_a_non_finite_loss_stops_the_run_and_the_checkpoint_resumes(
    method, config, tmp_path, monkeypatch
):
    """Weights poisoned with NaN once the first checkpoint is written (a learner that
    diverged): training stops with a message naming the episode, and the last checkpoint
    resumes the run."""
    from rampbench.agents import get_method

    cls = get_method(method)
    learn = cls.learn
    out = tmp_path / method

    def poisoned(self):
        if (resume_folder(out) / "checkpoint.pt").exists():
            for name in self.POLICY_MODULES:
                for p in getattr(self, name).parameters():
                    p.data.fill_(float("nan"))
        return learn(self)

    monkeypatch.setattr(cls, "learn", poisoned)
    with pytest.raises(TrainingError, match=r"training episode \d+: .*(nan|finite)") as err:
        train(method, EnvSettings(scenario="cut-in"), out, episodes=4, checkpoint_every=1,
              method_config=config)  # fmt: skip
    assert "last good checkpoint" in str(err.value)
    assert (resume_folder(out) / "checkpoint.pt").exists()
    assert not (out / "selection.json").exists()
    monkeypatch.setattr(cls, "learn", learn)
    train(method, EnvSettings(scenario="cut-in"), out, episodes=4, checkpoint_every=1,
          method_config=config, resume=True)  # fmt: skip
    assert (out / "selection.json").exists()
    assert [r["episode"] for r in _rows(out / "train_episodes.csv")] == ["0", "1", "2", "3"]


class _StoppedError(Exception):
    """Raised by a progress hook: training stops as a kill would stop it."""


def _stop_after(episodes: int):
    def hook(done, total, row):
        if done == episodes:
            raise _StoppedError

    return hook


def test_resuming_rows_of_other_columns_is_refused_with_a_reason(tmp_path):
    """An unfinished run begun by code that wrote other row columns is not continued
    into a CSV of mixed rows: one clear error (the run folder is left as it was)."""
    out = tmp_path / "run"
    with pytest.raises(_StoppedError):  # stopped after its first episode's checkpoint
        train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=0, episodes=2,
              checkpoint_every=1, method_config=TINY, progress=_stop_after(1))  # fmt: skip
    rows = (out / "train_episodes.csv").read_text().splitlines()
    header, first = rows[0].split(","), rows[1].split(",")
    keep = [i for i, name in enumerate(header) if name != "unsafe_starts"]  # older code
    older = [",".join(header[i] for i in keep), ",".join(first[i] for i in keep)]
    (out / "train_episodes.csv").write_text("\r\n".join(older) + "\r\n")
    with pytest.raises(TrainingError, match="columns of other code"):
        train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=0, episodes=2,
              checkpoint_every=1, method_config=TINY, resume=True)  # fmt: skip


def test_resume_state_stays_outside_the_run_folder_and_a_folder_of_older_code_resumes(
    tmp_path,
):
    """An unfinished run's checkpoint lives in its resume folder (none in the run folder:
    a results root holds what its readers need); a run folder in which an older
    rampbench kept its checkpoint resumes from it; selection leaves no resume state."""
    settings = EnvSettings(scenario="cut-in")
    whole, out = tmp_path / "whole", tmp_path / "run"
    train("per-hrl", settings, whole, seed=3, episodes=4, checkpoint_every=1, method_config=TINY)
    with pytest.raises(_StoppedError):
        train("per-hrl", settings, out, seed=3, episodes=4, checkpoint_every=1,
              method_config=TINY, progress=_stop_after(2))  # fmt: skip
    assert (resume_folder(out) / "checkpoint.pt").exists()
    assert not list(out.glob("*.pt"))
    with pytest.raises(TrainingError, match="--resume"):
        train("per-hrl", settings, out, seed=3, episodes=4, method_config=TINY)
    os.replace(resume_folder(out) / "checkpoint.pt", out / "checkpoint.pt")  # older layout
    train("per-hrl", settings, out, seed=3, episodes=4, checkpoint_every=1,
          method_config=TINY, resume=True)  # fmt: skip
    assert json.loads((out / "config.json").read_text())["resumes"][0]["episode"] == 2
    assert _rows(out / "train_episodes.csv") == _rows(whole / "train_episodes.csv")
    assert not resume_folder(out).exists() and not (out / "checkpoint.pt").exists()


def test_a_new_run_does_not_take_the_state_a_deleted_folder_left(tmp_path):
    """A run folder deleted part-way leaves its resume state behind; a new run in the
    same place starts from episode 0 (and asks for no --resume)."""
    import shutil

    settings, out = EnvSettings(scenario="cut-in"), tmp_path / "run"
    with pytest.raises(_StoppedError):
        train("per-hrl", settings, out, seed=4, episodes=3, checkpoint_every=1,
              method_config=TINY, progress=_stop_after(2))  # fmt: skip
    shutil.rmtree(out)
    train("per-hrl", settings, out, seed=4, episodes=3, method_config=TINY)
    assert "resumes" not in json.loads((out / "config.json").read_text())
    assert [r["episode"] for r in _rows(out / "train_episodes.csv")] == ["0", "1", "2"]


def test_a_packed_run_takes_its_resume_state_along(tmp_path):
    """What the Ray backend ships to a worker: the run folder and, for a training job,
    its resume state, which lands in the resume folder of the run where it is unpacked
    (a checkpoint an older rampbench kept in the folder never travels)."""
    from rampbench.backends import _pack, _unpack

    here, there = tmp_path / "here", tmp_path / "there"
    run = here / "runs" / "cut-in" / "per-hrl" / "seed0"
    run.mkdir(parents=True)
    (run / "train_episodes.csv").write_text("episode\n0\n")
    (run / "checkpoint.pt").write_bytes(b"legacy")
    resume_folder(run).mkdir(parents=True)
    (resume_folder(run) / "checkpoint.pt").write_bytes(b"state")
    _unpack(_pack(here, [run], resume=True), there)
    moved = there / run.relative_to(here)
    assert (moved / "train_episodes.csv").read_text() == "episode\n0\n"
    assert (resume_folder(moved) / "checkpoint.pt").read_bytes() == b"state"
    assert not (moved / "checkpoint.pt").exists() and not (there / ".resume").exists()
    _unpack(_pack(here, [run]), tmp_path / "bare")  # a condition job's: the folder alone
    assert not resume_folder(tmp_path / "bare" / run.relative_to(here)).exists()
