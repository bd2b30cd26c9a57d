"""The scenarios as gymnasium environments: API, determinism, outcomes, variants."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rampbench.scenarios  # noqa: F401  (registers the ids)
from rampbench.metrics import OUTCOMES
from rampbench.scenarios import make
from rampbench.traffic.flow import StationaryVehicle


@pytest.mark.parametrize("env_id", ["rampbench/CutIn-v0", "rampbench/CutOut-v0"])
@pytest.mark.parametrize("mode", ["hierarchical", "command"])
def test_check_env(env_id, mode):
    env = gym.make(env_id, config={"action_mode": mode})
    check_env(env.unwrapped, skip_render_check=True)


def _rollout(env, seed, steps=12):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    frames = [obs["vehicles"].copy()]
    positions = []
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(int(rng.integers(6)))
        frames.append(obs["vehicles"].copy())
        positions.append(np.array([v.position for v in env.road.vehicles]))
        if term or trunc:
            break
    return frames, positions


@pytest.mark.parametrize("scenario", ["cut-in", "cut-out"])
def test_seed_determines_episode(scenario):
    a, pa = _rollout(make(scenario), seed=7)
    b, pb = _rollout(make(scenario), seed=7)
    c, _ = _rollout(make(scenario), seed=8)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(pa, pb, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_cut_in_ego_starts_on_the_ramp():
    env = make("cut-in")
    obs, info = env.reset(seed=3)
    assert env.vehicle.lane_index == ("j", "k", 0)
    assert info["lane_id"] == env.layout.n_main  # the ramp lane id
    assert obs["ego"][13] == 1  # one lane change to the main road


@pytest.mark.parametrize("seed", range(4))
def test_cut_out_ego_starts_one_or_two_lanes_from_exit(seed):
    env = make("cut-out")
    _, info = env.reset(seed=seed)
    assert env.layout.n_main - info["lane_id"] in (1, 2)


@pytest.mark.parametrize("scenario", ["cut-in", "cut-out"])
def test_every_episode_ends_with_exactly_one_outcome(scenario):
    env = make(scenario)
    rng = np.random.default_rng(1)
    for seed in range(3):
        env.reset(seed=seed)
        done, info = False, {}
        while not done:
            _, _, term, trunc, info = env.step(int(rng.integers(6)))
            done = term or trunc
        assert info["outcome"] in OUTCOMES
        assert env.time <= env.config["duration"] + 1e-9


@pytest.mark.parametrize("terminal", [True, False])
def test_time_limit_is_terminal_unless_configured_as_a_truncation(terminal):
    env = make("cut-out", {"duration": 2.0, "time_limit_terminal": terminal})
    env.reset(seed=0)
    term = trunc = False
    info: dict = {}
    while not (term or trunc):
        _, _, term, trunc, info = env.step(2)  # lane keep, safe waypoint
    assert (info["outcome"], info["reason"]) == ("timeout", "time_limit")
    assert (term, trunc) == (terminal, not terminal)


def test_density_levels_are_physical():
    counts = {}
    for density in ("low", "medium", "high"):
        env = make("cut-out", {"density": density})
        counts[density] = np.mean([len(env.reset(seed=s) and env.road.vehicles) for s in range(5)])
    # window of 450 m x 3 lanes at 10 / 20 / 30 veh/km/lane, give or take the ego and gaps
    assert 8 < counts["low"] < 20 < counts["medium"] < 35 < counts["high"] < 50


def test_traffic_on_every_main_lane():
    env = make("cut-out")
    env.reset(seed=0)
    lanes = {env.layout.lane_ids[v.lane_index] for v in env.road.vehicles if v is not env.vehicle}
    assert set(range(env.layout.n_main)) <= lanes


@pytest.mark.parametrize("scenario", ["cut-in", "cut-out"])
def test_obstacle_is_parked_in_the_target_lane_inside_the_zone(scenario):
    env = make(scenario, {"obstacle": True})
    env.reset(seed=2)
    parked = [v for v in env.road.vehicles if isinstance(v, StationaryVehicle)]
    assert len(parked) == 1
    x0, x1 = env.layout.zone
    assert x0 <= parked[0].position[0] <= x1
    target = env.layout.n_main - 1 if scenario == "cut-in" else env.layout.n_main
    assert env.layout.lane_ids[parked[0].lane_index] == target
    env.step(0)
    assert parked[0].speed == 0


def test_render_rgb_array_headless():
    env = make("cut-in", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(1)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0
    env.close()


def test_sensing_modes_differ_in_range():
    seen = {}
    for mode in ("kalman", "onboard"):
        env = make("cut-out", {"sensing": {"mode": mode}})
        obs, _ = env.reset(seed=4)
        seen[mode] = obs["mask"].sum()
        dist = np.hypot(obs["vehicles"][:, 0], obs["vehicles"][:, 1])[obs["mask"] > 0]
        if mode == "onboard":
            assert dist.max() <= 60.0 + 5.0
            assert not obs["intentions"].any()
    assert seen["kalman"] > seen["onboard"]


def test_a_lane_change_start_reports_the_true_gaps_in_the_target_lane():
    from highway_env.vehicle.kinematics import Vehicle

    from rampbench.scenarios.truth import target_lane_gaps

    env = make("cut-out")
    env.reset(seed=0)
    ego, road = env.vehicle, env.road
    lane_index = ego.lane_index
    target = (lane_index[0], lane_index[1], 1 - lane_index[2])  # the other main lane
    road.vehicles = [v for v in road.vehicles if v is ego or v.lane_index != target]
    lane = road.network.get_lane(target)
    s, _ = lane.local_coordinates(ego.position)
    for ds, speed in ((12.0, ego.speed - 2.0), (-9.0, ego.speed + 3.0)):
        road.vehicles.append(Vehicle(road, lane.position(s + ds, 0.0), 0.0, speed))
    ego.target_lane_index = target
    road.invalidate()
    gaps = target_lane_gaps(road, ego, env.time)
    assert gaps["lead_gap"] == pytest.approx(12.0 - ego.LENGTH)  # bumper to bumper
    assert gaps["lag_gap"] == pytest.approx(9.0 - ego.LENGTH)
    assert gaps["lead_closing"] == pytest.approx(2.0) and gaps["lag_closing"] == pytest.approx(3.0)


def test_info_marks_lane_change_starts_and_changes_under_way():
    env = make("cut-out")
    env.reset(seed=1)
    starts, changing = [], []
    for _ in range(12):
        _, _, term, trunc, info = env.step(4)  # lane change, moderate waypoint
        starts.append(info["lane_change_start"])
        changing.append(info["changing_lane"])
        if term or trunc:
            break
    first = next(i for i, s in enumerate(starts) if s is not None)
    assert set(starts[first]) == {"time", "speed", "lead_gap", "lead_closing", "lag_gap",
                                  "lag_closing", "unsafe"}  # fmt: skip
    assert changing[first] and not any(changing[:first])
    assert all(s is None for s in starts[first + 1 : first + 3])  # reported once per start


def test_a_config_given_at_reset_rebuilds_the_planner():
    """reset(options={"config": ...}) changes the planner as a new environment with that
    config would have it: the same commands and trajectory, not the old planner's."""
    far = {"planner": {"min_lookahead_m": 80.0, "local_range_m": 20.0}}

    def trajectory(env, **reset):
        env.reset(seed=3, **reset)
        rows, done = [], False
        while not done:  # change, moderate: the lane speed's range decides the speed
            obs, _, terminated, truncated, _ = env.step(4)
            rows.append(tuple(obs["ego"][:3]))
            done = terminated or truncated
        return rows

    reconfigured = make("cut-in")
    before = trajectory(reconfigured)
    after = trajectory(reconfigured, options={"config": far})
    assert reconfigured.planner.config["min_lookahead_m"] == 80.0
    assert after == trajectory(make("cut-in", far))
    assert after != before
