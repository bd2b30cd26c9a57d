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
        "checkpoint.pt",
        "policy.pt",
        "last_policy.pt",
        "selection.json",
    ):
        assert (out / name).exists(), name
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
    assert not (out / "best_policy.pt").exists()  # folded into policy.pt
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
        if (out / "checkpoint.pt").exists():
            for name in self.POLICY_MODULES:
                for p in getattr(self, name).parameters():
                    p.data.fill_(float("nan"))
        return learn(self)

    monkeypatch.setattr(cls, "learn", poisoned)
    with pytest.raises(TrainingError, match=r"training episode \d+: .*(nan|finite)") as err:
        train(method, EnvSettings(scenario="cut-in"), out, episodes=4, checkpoint_every=1,
              method_config=config)  # fmt: skip
    assert "last good checkpoint" in str(err.value)
    assert (out / "checkpoint.pt").exists() and not (out / "selection.json").exists()
    monkeypatch.setattr(cls, "learn", learn)
    train(method, EnvSettings(scenario="cut-in"), out, episodes=4, checkpoint_every=1,
          method_config=config, resume=True)  # fmt: skip
    assert (out / "selection.json").exists()
    assert [r["episode"] for r in _rows(out / "train_episodes.csv")] == ["0", "1", "2", "3"]


def test_resuming_rows_of_other_columns_is_refused_with_a_reason(tmp_path):
    """An unfinished run begun by code that wrote other row columns is not continued
    into a CSV of mixed rows: one clear error (the run folder is left as it was)."""
    out = tmp_path / "run"
    train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=0, episodes=1,
          checkpoint_every=1, method_config=TINY)  # fmt: skip
    (out / "selection.json").unlink()  # unfinished again: a resume would go on
    rows = (out / "train_episodes.csv").read_text().splitlines()
    header, first = rows[0].split(","), rows[1].split(",")
    keep = [i for i, name in enumerate(header) if name != "unsafe_starts"]  # older code
    older = [",".join(header[i] for i in keep), ",".join(first[i] for i in keep)]
    (out / "train_episodes.csv").write_text("\r\n".join(older) + "\r\n")
    with pytest.raises(TrainingError, match="columns of other code"):
        train("per-hrl", EnvSettings(scenario="cut-in"), out, seed=0, episodes=2,
              checkpoint_every=1, method_config=TINY, resume=True)  # fmt: skip
