"""Eq. 7 (rampbench.scenarios.reward): versions, the crash-versus-timeout ordering and
the v2 speed-impact bound; the scenario's feasible-action mask."""

import numpy as np
import pytest

from rampbench.control.planner import CHANGE_ACTIONS, decode
from rampbench.scenarios import make
from rampbench.scenarios.reward import EpisodeReward, default_config


def _reward(version: str) -> EpisodeReward:
    return EpisodeReward({**default_config(), "version": version})


def test_a_crash_costs_clearly_more_than_a_timeout_in_v2_only():
    v2, v1 = _reward("v2"), _reward("v1")
    crash2 = sum(v2.parts({}, "collision", 0.5).values())
    timeout2 = sum(_reward("v2").parts({}, "timeout", 1.0).values())
    assert crash2 == pytest.approx(-2.5) and timeout2 == pytest.approx(-1.0)
    crash1 = sum(v1.parts({}, "collision", 0.5).values())
    assert crash1 == pytest.approx(-1.5)  # v1: barely worse than a timeout


def test_v2_speed_impact_is_bounded_per_episode_v1_is_not():
    w = default_config()
    v2, v1 = _reward("v2"), _reward("v1")
    total2 = sum(v2.parts({"speed_impact": -3.0}, None, 0.1)["speed_impact"] for _ in range(20))
    total1 = sum(v1.parts({"speed_impact": -3.0}, None, 0.1)["speed_impact"] for _ in range(20))
    assert total2 == pytest.approx(-w["speed_impact_cap"])
    assert total1 == pytest.approx(20 * -3.0 * w["speed_impact"])
    # so the worst success still beats the best timeout
    success = sum(_reward("v2").parts({"speed_impact": -50.0}, "success", 1.0).values())
    assert success > 0.0


def test_unknown_reward_version_is_refused():
    with pytest.raises(ValueError, match="reward version"):
        _reward("v3")


@pytest.mark.parametrize("scenario", ["cut-in", "cut-out"])
def test_action_mask_follows_lane_change_feasibility(scenario):
    env = make(scenario)
    obs, info = env.reset(seed=3)
    seen = set()
    for _ in range(60):
        feasible = env.lane_change_target() is not None
        mask = info["action_mask"]
        assert mask.dtype == np.int8 and np.array_equal(obs["action_mask"], mask)
        assert all(mask[a] == int(feasible) for a in CHANGE_ACTIONS)
        assert all(mask[a] == 1 for a in range(len(mask)) if a not in CHANGE_ACTIONS)
        seen.add(feasible)
        obs, _, terminated, truncated, info = env.step(1)  # keep, moderate
        if terminated or truncated:
            break
    assert False in seen  # cut-in: on the ramp; cut-out: before the deceleration lane
    assert decode(CHANGE_ACTIONS[0])[0] == 1
