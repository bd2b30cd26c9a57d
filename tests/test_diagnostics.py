"""Value calibration (`rampbench diagnose`): returns, per-decision values, failures."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rampbench.agents.per_hrl import PERHRL
from rampbench.config import EnvSettings
from rampbench.diagnostics import discounted_returns, value_calibration
from rampbench.evaluation import make_env, run_episode
from rampbench.training import load_run, train


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A smoke-trained PER-HRL run (3 episodes, learning from the first decisions)."""
    folder = tmp_path_factory.mktemp("diagnose") / "run"
    train("per-hrl", EnvSettings(scenario="cut-in"), folder, seed=0, episodes=3,
          method_config={"learning_starts": 32, "batch_size": 16}, profile="smoke")  # fmt: skip
    return folder


def test_discounted_returns():
    np.testing.assert_allclose(discounted_returns([1.0, 0.0, 2.0], 0.5), [1.5, 1.0, 2.0])
    assert discounted_returns([], 0.9).shape == (0,)


def test_value_calibration_of_a_trained_run(run):
    result = value_calibration(run, episodes=2, seed=70_000)
    assert set(result["levels"]) == {"upper", "lower"}
    assert sum(result["outcomes"].values()) == 2
    # the same greedy episodes, played by the evaluation loop, take as many decisions
    agent, config = load_run(run)
    env = make_env(EnvSettings(**config["env_settings"]), agent.action_mode)
    decisions = sum(run_episode(env, agent, 70_000 + i)[0]["decisions"] for i in range(2))
    assert result["decisions"] == decisions
    for level in result["levels"].values():
        lo, hi = level["value_range"]
        assert np.isfinite([lo, hi]).all() and lo <= level["mean_value"] <= hi
        assert level["mean_error"] == pytest.approx(level["mean_value"] - level["mean_return"])


def test_a_method_without_values_is_refused(run, monkeypatch):
    monkeypatch.setattr(PERHRL, "value_estimates", lambda self: None)
    with pytest.raises(ValueError, match="exposes no value estimates"):
        value_calibration(run, episodes=1)


def test_diagnose_command(run):
    r = subprocess.run(
        [sys.executable, "-m", "rampbench.cli", "diagnose", "--run", str(run), "--episodes", "1",
         "--json"], capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["method"] == "per-hrl" and result["episodes"] == 1
    missing = subprocess.run(
        [sys.executable, "-m", "rampbench.cli", "diagnose", "--run", str(run.parent / "none")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert missing.returncode != 0 and "is not a folder" in missing.stderr


@pytest.mark.parametrize(
    ("method", "levels"),
    [("robust-hrl", {"option", "planner"}), ("d3qn-ddpg", {"upper", "lower"}),
     ("hids-drl", {"ids"})],
)  # fmt: skip
def test_every_learner_exposes_its_values(method, levels, tmp_path):
    folder = tmp_path / method
    train(method, EnvSettings(scenario="cut-out"), folder, seed=0, episodes=2,
          method_config={"learning_starts": 16, "batch_size": 8}, profile="smoke")  # fmt: skip
    result = value_calibration(folder, episodes=1, seed=70_000)
    assert set(result["levels"]) == levels
    every = {"option", "planner", "upper", "lower"}  # levels that decide at every decision
    for name, level in result["levels"].items():
        if name in every:
            assert level["decisions"] == result["decisions"]
        else:  # a segment level: every `upper_every` / `ids_every` decisions
            assert 0 < level["decisions"] < result["decisions"]
        assert np.isfinite(level["value_range"]).all()


def test_lane_change_summary_counts_short_gaps_and_first_decisions():
    from rampbench.diagnostics import lane_change_summary

    nan = float("nan")
    starts = [
        {"time": 0.3, "lead_gap": 2.0, "lag_gap": nan, "outcome": "collision"},
        {"time": 4.0, "lead_gap": 20.0, "lag_gap": 30.0, "outcome": "success"},
        {"time": 6.0, "lead_gap": nan, "lag_gap": 4.0, "outcome": "success"},
    ]
    s = lane_change_summary(starts, {"during a lane change": 1}, decision_s=0.5)
    assert (s["starts"], s["first_decision"], s["short_gap"], s["short_gap_collided"]) == (
        3,
        1,
        2,
        1,
    )
    assert s["first_decision_collided"] == 1
    assert (s["median_lead_gap"], s["median_lag_gap"]) == (11.0, 17.0)
    assert s["collisions"] == {"during a lane change": 1}
    empty = lane_change_summary([], {}, decision_s=0.5)
    assert empty["median_lead_gap"] is None and empty["starts"] == 0
    assert s["unsafe"] is None
    judged = lane_change_summary(starts, {}, decision_s=0.5, is_unsafe=lambda s: s["time"] > 1)
    assert judged["unsafe"] == 2


def test_diagnose_places_every_collision_in_a_lane_change_phase(run):
    result = value_calibration(run, episodes=3, seed=70_000)
    lc = result["lane_changes"]
    assert sum(lc["collisions"].values()) == result["outcomes"].get("collision", 0)
    assert lc["starts"] >= lc["short_gap"] >= lc["short_gap_collided"] >= 0
    assert lc["starts"] >= lc["unsafe"] >= lc["short_gap"]  # a short gap is unsafe


def test_diagnose_reads_the_last_policy_when_asked(run, tmp_path):
    import shutil

    import torch

    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    agent, _ = load_run(copy)
    with torch.no_grad():
        for p in agent.net.parameters():
            p.mul_(1.5)  # other weights than the selected ones
    agent.save(copy / "last_policy.pt")
    selected = value_calibration(copy, episodes=1, seed=70_000)
    last = value_calibration(copy, episodes=1, seed=70_000, policy="last")
    assert last["policy"] == "last" and selected["policy"] == "selected"
    assert last["levels"]["upper"]["mean_value"] != selected["levels"]["upper"]["mean_value"]
    (copy / "last_policy.pt").unlink()
    with pytest.raises(FileNotFoundError, match="last_policy.pt"):
        value_calibration(copy, episodes=1, policy="last")
    with pytest.raises(ValueError, match="unknown policy"):
        value_calibration(copy, episodes=1, policy="best")


def test_diagnose_flags_an_actor_pinned_at_a_bound(tmp_path):
    """A HIDS-DRL run whose actor sits deep in tanh's tail: its desired speed never leaves
    the bound, and diagnose says so; a fresh actor is not flagged."""
    import torch

    folder = tmp_path / "hids-drl"
    train("hids-drl", EnvSettings(scenario="cut-in"), folder, seed=0, episodes=1,
          method_config={"learning_starts": 10**6}, profile="smoke")  # fmt: skip
    fresh = value_calibration(folder, episodes=1, seed=70_000)["actor"]
    assert fresh is not None and not fresh["pinned"]
    policy = torch.load(folder / "policy.pt")
    bias = [k for k in policy["actor"] if k.endswith("bias")][-1]  # the output layer's
    policy["actor"][bias].fill_(-94.0)
    torch.save(policy, folder / "policy.pt")
    pinned = value_calibration(folder, episodes=1, seed=70_000)["actor"]
    assert pinned == {"min": -1.0, "max": -1.0, "pinned": True}
