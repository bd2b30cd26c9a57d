"""Baselines: shapes, a learning step, target networks, shield, IDS, save / load, and a
smoke run through the shared training loop."""

import numpy as np
import pytest
import torch

from baselines.d3qn_ddpg import CHANGE, D3QNDDPG, d3qn_state
from baselines.hids_drl import HIDSDRL, hids_state
from baselines.robust_hrl import STATE_DIM, RobustHRL, robust_state
from rampbench.agents import available_methods
from rampbench.agents.base import EGO
from rampbench.agents.common import (
    DECISION_S,
    EXPLORE_HOLD_S,
    ContinuousExploration,
    history_sequence,
)
from rampbench.config import EnvSettings
from rampbench.evaluation import make_env
from rampbench.scenarios.ramp_env import RampEnv
from rampbench.training import train

SMALL = {"learning_starts": 8, "batch_size": 8, "buffer_size": 500}


def _make(cls, scenario="cut-in", **config):
    env = make_env(EnvSettings(scenario=scenario), cls.action_mode)
    return env, cls(env.observation_space, env.action_space, config={**SMALL, **config}, seed=0)


def _collect(env, agent, steps=40):
    """Transitions into the replay without learning (learning_starts out of reach)."""
    agent.config["learning_starts"] = 10**9
    obs, _ = env.reset(seed=1)
    agent.reset()
    for _ in range(steps):
        a = agent.act(obs, deterministic=False)
        nxt, r, te, tr, info = env.step(a)
        agent.observe(obs, a, r, nxt, te, tr, info)
        obs = nxt
        if te or tr:
            obs, _ = env.reset(seed=2)
            agent.reset()


def test_all_baselines_are_registered():
    methods = available_methods()
    for name in ("robust-hrl", "d3qn-ddpg", "hids-drl", "per-hrl", "rule-based", "random"):
        assert name in methods and methods[name].description


def test_robust_hrl_state_and_shapes():
    env, agent = _make(RobustHRL)
    obs, _ = env.reset(seed=0)
    assert robust_state(obs).shape == (STATE_DIM,) == (15,)  # the paper's 14 + time left
    assert agent.action_space.contains(agent.act(obs))
    q = agent.options(torch.zeros(3, agent.config["history"], STATE_DIM))
    assert q.shape == (3, 2)


@pytest.mark.parametrize("state", [robust_state, d3qn_state, hids_state])
def test_every_baseline_state_carries_the_time_left(state):
    """The time limit is terminal, a Markov ending only for a learner that sees the clock."""
    env = make_env(EnvSettings(scenario="cut-in"), "command")
    obs, _ = env.reset(seed=0)
    later = {k: v.copy() for k, v in obs.items()}
    later["ego"][EGO["time_left"]] -= 20.0
    diff = state(obs) - state(later)
    assert np.count_nonzero(diff) == 1 and diff.max() == pytest.approx(20.0 / 30.0)


@pytest.mark.parametrize("cls", [RobustHRL, D3QNDDPG, HIDSDRL])
def test_learning_step_lowers_loss_on_a_fixed_batch(cls):
    env, agent = _make(cls)
    _collect(env, agent)
    replays = [v for k, v in vars(agent).items() if "replay" in k]
    rng = np.random.default_rng(0)
    for replay in replays:  # freeze one batch: sample() keeps returning it
        fixed = replay.sample(8)
        for key in fixed[2]:  # rewards of unit scale, so the fit is above the input noise
            if key.startswith("reward"):
                fixed[2][key] = rng.normal(0.0, 1.0, fixed[2][key].shape).astype(np.float32)
        replay.sample = lambda *a, fixed=fixed, **k: fixed
    first = agent.learn()["loss"]
    for _ in range(60):
        last = agent.learn()["loss"]
    assert last < first


def test_target_networks_update_as_configured():
    env, agent = _make(RobustHRL, target_update=3)
    _collect(env, agent)
    before = [p.clone() for p in agent.options_target.parameters()]
    agent.learn()
    agent.learn()
    assert all(
        torch.equal(a, b) for a, b in zip(before, agent.options_target.parameters(), strict=True)
    )
    agent.learn()  # the 3rd update syncs
    synced = all(
        torch.equal(a, b)
        for a, b in zip(agent.options.parameters(), agent.options_target.parameters(), strict=True)
    )
    assert synced
    env, td3 = _make(HIDSDRL, tau=0.5, policy_delay=1)
    _collect(env, td3)
    old = [p.clone() for p in td3.actor_target.parameters()]
    td3.learn()
    moved = [not torch.equal(a, b) for a, b in zip(old, td3.actor_target.parameters(), strict=True)]
    assert any(moved)  # soft update with tau


def test_shield_masks_an_unsafe_lane_change():
    env, agent = _make(D3QNDDPG)
    obs = _gap_scene(env, -3.0)  # alongside
    assert agent.shield(obs)[CHANGE] == 0.0
    obs["vehicles"][0, 0] = -80.0  # far behind: safe
    assert agent.shield(obs)[CHANGE] == 1.0
    agent.epsilon = 1.0
    obs["vehicles"][0, 0] = -3.0
    for _ in range(20):  # even exploring, a masked change is never chosen
        agent.reset()
        assert agent.act(obs, deterministic=False)[0] == 0.0


def test_ids_reaches_idm_desired_speed():
    _, agent = _make(HIDSDRL, scenario="cut-out")
    env = make_env(EnvSettings(scenario="cut-out", density="low"), "command")
    target = 18.0
    limit = 30.0
    with torch.no_grad():  # make the actor output the IDS of 18 m/s everywhere
        for p in agent.actor.parameters():
            p.zero_()
        a = 2 * (target - agent.config["ids_min"]) / (limit - agent.config["ids_min"]) - 1
        agent.actor[-2].bias.fill_(float(np.arctanh(a)))
    obs, _ = env.reset(seed=3)
    agent.reset()
    speeds = []
    for _ in range(30):
        obs, _, te, tr, _ = env.step(agent.act(obs))
        speeds.append(obs["ego"][EGO["speed"]])
        if te or tr:
            break
    assert abs(np.median(speeds[-6:]) - target) < 1.5


@pytest.mark.parametrize("cls", [RobustHRL, D3QNDDPG, HIDSDRL])
def test_save_load_round_trip(cls, tmp_path):
    env, agent = _make(cls)
    obs, _ = env.reset(seed=0)
    agent.save(tmp_path / "policy.pt")
    _, other = _make(cls)
    for p in [*other.__dict__.values()]:
        if isinstance(p, torch.nn.Module):
            for q in p.parameters():
                q.data.add_(1.0)
    other.load(tmp_path / "policy.pt")
    agent.reset()
    other.reset()
    np.testing.assert_array_equal(np.asarray(agent.act(obs)), np.asarray(other.act(obs)))


@pytest.mark.parametrize("method", ["robust-hrl", "d3qn-ddpg", "hids-drl"])
def test_smoke_run_through_the_shared_training_loop(method, tmp_path):
    out = tmp_path / method
    train(method, EnvSettings(scenario="cut-out"), out, episodes=2, checkpoint_every=1,
          method_config={"learning_starts": 16, "batch_size": 8})  # fmt: skip
    assert (out / "selection.json").exists() and (out / "policy.pt").exists()


def _decisions_per_episode(env) -> int:
    cfg = env.unwrapped.config
    return int(cfg["duration"] * cfg["policy_frequency"])


def test_reward_shaping_never_outweighs_an_outcome():
    """Each baseline's own shaping terms, at their worst on every decision of a whole
    episode, stay within SHAPING_PER_EPISODE (under the collision penalty)."""
    from rampbench.agents.common import SHAPING_PER_EPISODE

    env, d3qn = _make(D3QNDDPG)
    n = _decisions_per_episode(env)
    collision = abs(env.unwrapped.config["reward"]["collision"])
    assert collision > SHAPING_PER_EPISODE
    obs, _ = env.reset(seed=0)
    obs["ego"][EGO["speed"]] = 0.0  # standing still: the speed term at its maximum
    worst = 0.0
    for accel in [5.0, -5.0] * (n // 2):  # full jerk every decision
        worst += d3qn.lower_reward(obs, 0.0, accel)
    assert -SHAPING_PER_EPISODE <= worst < 0.0
    obs["ego"][EGO["speed"]] = 30.0
    obs["vehicles"][:] = 0.0
    obs["mask"][:] = 0.0
    obs["vehicles"][0] = [8.0, 0.0, 30.0, 0, 0, 0, obs["ego"][EGO["lane_id"]]]  # 3 m ahead
    obs["mask"][0] = 1.0
    assert d3qn.lower_reward(obs, 0.0, 0.0) <= -d3qn.config["headway_weight"]  # counted

    env, robust = _make(RobustHRL)
    obs, _ = env.reset(seed=0)
    far = {k: v.copy() for k, v in obs.items()}
    far["ego"][EGO["x"]] += 1000.0  # any progress pays at most its weight
    best = n * robust.hybrid_reward(obs, far, 0.0)
    assert best <= SHAPING_PER_EPISODE
    near = {k: v.copy() for k, v in obs.items()}
    near["vehicles"][:] = 0.0
    near["mask"][:] = 0.0
    near["vehicles"][0] = [6.0, 0.0, 0.0, 0, 0, 0, near["ego"][EGO["lane_id"]]]  # 1 m gap
    near["mask"][0] = 1.0
    assert n * robust.hybrid_reward(obs, near, 0.0) >= -SHAPING_PER_EPISODE

    env, hids = _make(HIDSDRL)
    obs, _ = env.reset(seed=0)
    obs["ego"][EGO["speed"]] = 0.0  # standing still: the speed term at its worst
    assert -SHAPING_PER_EPISODE <= n * hids.speed_shaping(obs) < 0.0


def test_learners_share_one_exploration_schedule():
    per_hrl = _make(available_methods()["per-hrl"])[1]
    agents = [per_hrl, _make(D3QNDDPG)[1], _make(HIDSDRL)[1]]
    for episode in (0, 300, 600, 1400):
        for agent in agents:
            agent.schedule(episode, 1500)
        assert len({round(a.epsilon, 9) for a in agents}) == 1
    assert agents[0].epsilon == pytest.approx(0.05)


def test_continuous_levels_explore_uniformly_with_probability_epsilon():
    env, agent = _make(HIDSDRL)
    s = np.zeros(hids_state(env.reset(seed=0)[0]).shape, np.float32)
    agent.schedule(0, 1500)  # ε = 1: uniform over [-1, 1], whatever the actor says
    wide = np.array([agent._choose(s, deterministic=False) for _ in range(400)])
    assert wide.min() < -0.8 and wide.max() > 0.8 and abs(wide.mean()) < 0.15
    agent.schedule(1500, 1500)  # ε = 0.05: mostly the actor plus Gaussian noise
    agent.reset()
    greedy = agent._choose(s, deterministic=True)
    near = np.array([agent._choose(s, deterministic=False) for _ in range(400)])
    assert np.mean(np.abs(near - greedy) < 0.6) > 0.9
    assert agent._choose(s, deterministic=True) == greedy


def _random_runs(actions: np.ndarray, actor: float) -> list[int]:
    """Lengths of the runs of equal actions that are not the (noise-free) actor's."""
    runs, length = [], 0
    for i, a in enumerate(actions):
        if a != actor and i > 0 and a == actions[i - 1]:
            length += 1
        else:
            if length:
                runs.append(length)
            length = 1 if a != actor else 0
    return runs + ([length] if length else [])


def test_random_continuous_actions_are_held_for_a_share_epsilon_of_choices():
    rng = np.random.default_rng(0)
    explore = ContinuousExploration(max_hold=8, noise=0.0)  # no noise: random = not 0.3
    for epsilon in (0.05, 0.3, 1.0):
        actions = np.array([explore(0.3, rng, epsilon) for _ in range(40_000)])
        assert np.mean(actions != 0.3) == pytest.approx(epsilon, abs=0.02)
    runs = _random_runs(np.array([explore(0.3, rng, 0.3) for _ in range(40_000)]), 0.3)
    assert max(runs) == 8 and min(runs) == 1
    assert np.mean(runs) == pytest.approx(4.5, abs=0.3)  # n ~ U{1..8}: E[n] = 4.5


def test_a_held_random_action_ends_with_the_episode():
    rng = np.random.default_rng(1)
    explore = ContinuousExploration(max_hold=8, noise=0.0)
    while explore.left == 0:  # until a hold of more than one choice starts
        held = explore(0.3, rng, 1.0)
    assert explore(0.3, rng, 0.0) == held  # ε = 0 does not cut a hold short ...
    explore.reset()
    assert explore(0.3, rng, 0.0) == 0.3  # ... an episode's end does


def test_hold_one_is_per_choice_epsilon_uniform():
    rng = np.random.default_rng(2)
    explore = ContinuousExploration(max_hold=1, noise=0.0)
    assert explore.start_probability(0.2) == pytest.approx(0.2)
    actions = np.array([explore(0.3, rng, 0.5) for _ in range(20_000)])
    random = actions[actions != 0.3]
    assert np.mean(actions != 0.3) == pytest.approx(0.5, abs=0.02)
    assert np.mean(random[1:] == random[:-1]) < 0.01  # nothing held


def test_holds_are_four_seconds_at_the_scenarios_decision_period():
    assert RampEnv.default_config()["policy_frequency"] * DECISION_S == 1.0
    assert D3QNDDPG.default_config()["explore_hold"] * DECISION_S == EXPLORE_HOLD_S
    hids = HIDSDRL.default_config()
    assert hids["explore_hold"] * hids["ids_every"] * DECISION_S == EXPLORE_HOLD_S


def test_history_sequence_pads_with_zeros_or_the_first_frame():
    frames = [np.full(2, 1.0), np.full(2, 2.0)]
    np.testing.assert_array_equal(history_sequence(frames, 4), [[0, 0], [0, 0], [1, 1], [2, 2]])
    np.testing.assert_array_equal(
        history_sequence(frames, 4, "first"), [[1, 1], [1, 1], [1, 1], [2, 2]]
    )
    long = [np.full(2, float(i)) for i in range(6)]
    np.testing.assert_array_equal(history_sequence(long, 3, "first")[:, 0], [3, 4, 5])
    with pytest.raises(ValueError, match="padding"):
        history_sequence(frames, 4, "mirror")


@pytest.mark.parametrize("method", ["per-hrl", "robust-hrl"])
@pytest.mark.parametrize("padding", ["zeros", "first"])
def test_a_stored_next_history_is_the_one_the_agent_then_acts_on(method, padding):
    """Each transition's ``next_seq`` must equal the history of the next act(), from an
    episode's first decision (padded) to a full window."""
    env = make_env(EnvSettings(scenario="cut-in"), available_methods()[method].action_mode)
    agent = available_methods()[method](
        env.observation_space, env.action_space,
        config={**SMALL, "learning_starts": 10**9, "history_padding": padding}, seed=0,
    )  # fmt: skip
    obs, _ = env.reset(seed=3)
    agent.reset()
    stored = None
    for step in range(6):
        a = agent.act(obs, deterministic=False)
        if step == 0 and padding == "first":  # every row is the first frame
            assert (agent._last_seq == agent._last_seq[-1]).all()
        if step == 0 and padding == "zeros":
            assert not agent._last_seq[0].any() and agent._last_seq[-1].any()
        if stored is not None:
            np.testing.assert_array_equal(agent._last_seq, stored)
        nxt, r, te, tr, info = env.step(a)
        agent.observe(obs, a, r, nxt, te, tr, info)
        stored = agent.replay.data["next_seq"][len(agent.replay) - 1].copy()
        obs = nxt
    assert stored is not None


def _gap_scene(env, behind: float) -> dict:
    """An observation in the change zone with one target-lane vehicle ``behind`` m back."""
    obs, _ = env.reset(seed=0)
    obs["ego"][EGO["can_change"]] = 1.0
    lane = obs["ego"][EGO["lane_id"]]
    target = lane + obs["ego"][EGO["goal_direction"]]
    obs["vehicles"][:] = 0.0
    obs["mask"][:] = 0.0
    obs["vehicles"][0] = [behind, 4.0, obs["ego"][EGO["speed"]] + 5, 0, 0, 0, target]
    obs["mask"][0] = 1.0
    return obs


def test_the_shield_is_consulted_at_every_decision_and_a_gap_that_opens_is_taken(monkeypatch):
    """The shield runs at every decision, and the upper level may change the decision
    after the shield opens (the defect: a KEEP chosen while it was closed was held for
    5 decisions, so a gap that opened in between was never taken)."""
    env, agent = _make(D3QNDDPG, upper_every=5)  # even with segments, the shield cuts them
    calls = []
    shield = agent.shield
    monkeypatch.setattr(agent, "shield", lambda obs: calls.append(1) or shield(obs))
    closed, opened = _gap_scene(env, -3.0), _gap_scene(env, -80.0)
    with torch.no_grad():  # an upper level that prefers changing wherever it may
        agent.upper.advantage.bias[:] = torch.tensor([0.0, 10.0])
    agent.reset()
    kinds = [agent.act(closed)[0] for _ in range(2)] + [agent.act(opened)[0]]
    assert len(calls) == 3  # consulted at every decision
    assert kinds == [0.0, 0.0, 1.0]  # held back while closed, changes once it opens


def test_the_shield_uses_eq_7s_unsafe_thresholds():
    from rampbench.scenarios.reward import default_config

    _, agent = _make(D3QNDDPG)
    reward = default_config()
    assert agent.config["shield_gap_m"] == reward["lc_safe_gap_m"]
    assert agent.config["shield_ttc_s"] == reward["lc_safe_ttc_s"]


def test_the_benefit_stays_in_its_bounds():
    env, agent = _make(D3QNDDPG)
    for behind in (-80.0, -3.0):
        obs = _gap_scene(env, behind)
        for speed in (0.0, 15.0, 40.0):
            obs["vehicles"][0, 2] = speed
            assert 0.0 <= agent.benefit(obs) <= 1.0


def test_lower_next_state_carries_the_next_upper_choice():
    """The lower level's stored next state is conditioned on the upper choice the greedy
    policy makes there, not on the choice of the decision just taken."""
    env, agent = _make(D3QNDDPG)
    agent.config["learning_starts"] = 10**9
    with torch.no_grad():
        agent.upper.advantage.bias[:] = torch.tensor([0.0, 10.0])  # changes where allowed
    obs = _gap_scene(env, -3.0)  # closed: keep
    agent.reset()
    action = agent.act(obs, deterministic=True)
    nxt = _gap_scene(env, -80.0)  # open at the next state: change
    agent.observe(obs, action, 0.0, nxt, False, False, {})
    s2 = agent.lower_replay.data["s2"][0]
    assert list(s2[-2:]) == [0.0, 1.0]  # the next state's choice: change
    assert list(agent.lower_replay.data["s"][0][-2:]) == [1.0, 0.0]  # this one's: keep


@pytest.mark.parametrize("cls", [D3QNDDPG, HIDSDRL])
def test_the_actor_loss_pulls_a_saturated_actor_back(cls):
    """With the pre-tanh penalty, an actor pinned deep in tanh's tail (where −Q's
    gradient is zero in float32) gets a gradient that moves it back toward the range."""
    env, agent = _make(cls)
    with torch.no_grad():
        agent.actor[-2].bias.fill_(-94.0)  # the pre-tanh output of the saturated seed
    from rampbench.agents.common import actor_objective

    critic = agent.critic if cls is D3QNDDPG else agent.critics[0]
    width = agent.actor[0].in_features
    s = torch.zeros(8, width)
    agent.actor.zero_grad()
    actor_objective(agent.actor, critic, s, 0.0).backward()
    assert float(agent.actor[-2].bias.grad.abs().max()) == 0.0  # the defect: no gradient
    agent.actor.zero_grad()
    actor_objective(agent.actor, critic, s, agent.config["preact_penalty"]).backward()
    assert float(agent.actor[-2].bias.grad.max()) < 0.0  # descending raises the bias


def test_a_pinned_actor_is_seen_in_its_evaluation_rows():
    """An actor at a bound for a whole episode: actor_min = actor_max = the bound."""
    from rampbench.evaluation import run_episode

    env, agent = _make(HIDSDRL)
    with torch.no_grad():
        agent.actor[-2].bias.fill_(-94.0)
    row, _ = run_episode(env, agent, seed=10_000)
    assert row["actor_min"] == row["actor_max"] == -1.0


def test_unsafe_starts_in_the_rows_equal_a_hand_count():
    """The rows' lane-change columns equal a count made step by step from the
    environment's own reports, with eq. 7's rule applied by hand to the true gaps."""
    import math

    from rampbench.agents.reference import RandomMethod
    from rampbench.evaluation import run_episode

    env = make_env(EnvSettings(scenario="cut-out", density="high"), "hierarchical")
    reward = env.unwrapped.config["reward"]
    starts = unsafe = 0
    shortest = math.inf
    for seed in range(10_000, 10_012):
        agent = RandomMethod(env.observation_space, env.action_space, seed=seed)
        row, _ = run_episode(env, agent, seed)
        agent = RandomMethod(env.observation_space, env.action_space, seed=seed)
        obs, _ = env.reset(seed=seed)
        agent.reset()
        done, hand = False, []
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act(obs))
            done = terminated or truncated
            if info["lane_change_start"]:
                hand.append(info["lane_change_start"])
        by_hand = 0
        for start in hand:
            for side in ("lead", "lag"):
                gap, closing = start[f"{side}_gap"], start[f"{side}_closing"]
                if not math.isnan(gap) and (gap < reward["lc_safe_gap_m"] or (
                        closing > 0 and gap / closing < reward["lc_safe_ttc_s"])):  # fmt: skip
                    by_hand += 1
                    break
        gaps = [g for s in hand for g in (s["lead_gap"], s["lag_gap"]) if not math.isnan(g)]
        assert row["lane_change_starts"] == len(hand)
        assert row["unsafe_starts"] == by_hand
        assert (math.isnan(row["min_start_gap_m"]) and not gaps) or row["min_start_gap_m"] == min(
            gaps
        )
        starts, unsafe = starts + len(hand), unsafe + by_hand
        shortest = min([shortest, *gaps])
    assert starts > 10 and 0 < unsafe < starts  # the episodes hold both kinds
