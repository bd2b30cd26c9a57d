"""Drivers who may not yield (traffic.drivers): the cooperation rule on hand-made scenes,
in the object path and the compiled core alike; the mix's config; hidden parameters that
no method sees."""

import numpy as np
import pytest

from rampbench.control.planner import LANE_KEEP, encode
from rampbench.scenarios import make
from rampbench.traffic import drivers
from rampbench.traffic import kernels as k
from rampbench.traffic.flow import DriverVehicle


def _scene(cooperation: float, reaction: float, lateral: float, heading: float,
           ahead: float, core: str = "objects"):  # fmt: skip
    """A cut-in road with one driver in main lane 1 at x = 300 m, 20 m/s, and the ego
    ``ahead`` metres in front of it, ``lateral`` metres right of the lane's centre,
    heading ``heading`` rad (negative: toward the lane), at 20 m/s."""
    env = make("cut-in", {"density": 1e-6, "traffic_core": core})
    env.reset(seed=0)
    road, lay = env.road, env.layout
    road.vehicles[:] = [env.vehicle]
    lane_index, s = lay.main_lane_at(1, 300.0)
    lane = road.network.get_lane(lane_index)
    driver = drivers.Driver(cooperation, 1.5, 7.0, 1.5, 2.0, 0.2, reaction)
    v = DriverVehicle(road, lane.position(s, 0.0), 0.0, 20.0, target_speed=25.0, driver=driver)
    v.target_lane_index = lane_index
    v.vid = 99
    road.vehicles.append(v)
    ego = env.vehicle
    ego.position = lane.position(s + ahead, lateral)
    ego.heading, ego.speed = heading, 20.0
    ego.lane_index = road.network.get_closest_lane_index(ego.position, ego.heading)
    ego.lane = road.network.get_lane(ego.lane_index)
    road.invalidate()
    return env, v, lane_index


def _leader(env, v, lane_index, core: str):
    if core == "objects":
        return v.leader(lane_index)
    state = env.road.core._state(env.road)
    t = env.road.core.table
    me = state.rows[id(v)]
    row = k.cooperative_leader(state.ef, state.ei, t.lf, t.li, t.search, t.offsets, me,
                               t.index[lane_index])  # fmt: skip
    return state.entities[row] if row >= 0 else None


@pytest.mark.parametrize("core", ["objects", "compiled"])
def test_the_cooperation_rule(core):
    # the ego 2.5 m off the lane's centre, 15 m ahead, closing at 20 sin(0.1) = 2 m/s: in
    # the lane in 0.25 s, still 15.0 m ahead; the driver wants 7 + 20 * 1.5 = 37 m
    # behind it, so it yields when 15.0 >= (1 - c) * 37: c above 0.6
    entering = {"lateral": 2.5, "heading": -0.1, "ahead": 15.0}
    for c, expected in ((1.0, True), (0.7, True), (0.5, False), (0.2, False), (0.0, False)):
        env, v, lane = _scene(c, 0.0, core=core, **entering)
        assert (_leader(env, v, lane, core) is env.vehicle) == expected, c
    # from the centre of the lane beside (watched from the manoeuvre's start), closing at
    # 2 m/s: in the lane in 1 s, 14.9 m ahead
    for c, expected in ((1.0, True), (0.7, True), (0.5, False)):
        env, v, lane = _scene(c, 0.0, lateral=4.0, heading=-0.1, ahead=15.0, core=core)
        assert (_leader(env, v, lane, core) is env.vehicle) == expected, c
    # a driver yields only once it has watched the entering car for its reaction time
    env, v, lane = _scene(1.0, 0.3, core=core, **entering)
    assert _leader(env, v, lane, core) is None
    if core == "objects":
        v.watch_t = 0.3
        assert v.leader(lane) is env.vehicle
    # not moving toward the lane: not entering, whatever the cooperation
    env, v, lane = _scene(1.0, 0.0, lateral=2.5, heading=0.0, ahead=15.0, core=core)
    assert _leader(env, v, lane, core) is None
    # in the lane (its closest lane): the leader of every driver, a c = 0 one too
    env, v, lane = _scene(0.0, 0.0, lateral=1.5, heading=-0.1, ahead=15.0, core=core)
    assert _leader(env, v, lane, core) is env.vehicle


def test_a_non_yielding_driver_never_follows_the_ego_before_it_is_in_its_lane(monkeypatch):
    """Whole episodes, every main-road driver c = 0, the ego changing at once: whenever a
    driver's leader is the ego, the ego's closest lane is that driver's lane (or one that
    highway-env's connected-lane search continues it with: on cut-out, the exit ramp is a
    next lane of every main lane)."""
    calls = []
    original = DriverVehicle.leader

    def leader(self, lane_index):
        found = original(self, lane_index)
        if found is not None and found.vid == 0:
            searched = [lane for lane, _ in self.road._search_lanes(lane_index)]
            calls.append(any(found.lane is lane for lane in searched))
        return found

    monkeypatch.setattr(DriverVehicle, "leader", leader)
    never = {"preset": "mixed", "non_yielding_fraction": 1.0}
    config = {"traffic_core": "objects", "density": "high", "traffic": {"drivers": never}}
    for scenario in ("cut-in", "cut-out"):
        env = make(scenario, config)
        for seed in range(3):
            _, info = env.reset(seed=seed)
            done = False
            while not done:
                action = 3 if info["action_mask"][3] else 0
                _, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
    assert calls and all(calls)


def test_hidden_parameters_reach_no_observation_or_info():
    def first(cooperation):
        config = {"traffic": {"drivers": {"preset": "mixed", "non_yielding_fraction": 0.0,
                                          "cooperation": [cooperation, cooperation]}}}  # fmt: skip
        env = make("cut-in", config)
        obs, info = env.reset(seed=4)
        return env, obs, info

    env0, obs0, info0 = first(0.3)
    env1, obs1, info1 = first(1.0)
    for key in obs0:
        np.testing.assert_array_equal(obs0[key], obs1[key])
    assert info0.keys() == info1.keys()
    flat = repr(info0)
    for name in drivers.Driver.__dataclass_fields__:
        assert name not in flat
    hidden0, hidden1 = env0.hidden_drivers(), env1.hidden_drivers()
    assert hidden0.keys() == hidden1.keys() and hidden0
    assert {d["cooperation"] for d in hidden0.values()} == {0.3}
    assert {d["cooperation"] for d in hidden1.values()} == {1.0}


def test_stock_preset_is_highway_envs_driver():
    env = make("cut-in", {"traffic": {"drivers": {"preset": "highway-env"}}})
    env.reset(seed=0)
    assert env.hidden_drivers() == {}
    assert not any(isinstance(v, DriverVehicle) for v in env.road.vehicles)


@pytest.mark.parametrize(
    ("section", "key"),
    [({"preset": "polite"}, "preset"), ({"non_yielding_fraction": 1.5}, "non_yielding_fraction"),
     ({"cooperation": [0.5, 1.2]}, "cooperation"), ({"reaction_s": [1.0, 0.5]}, "reaction_s"),
     ({"speed": 3}, "speed")],
)  # fmt: skip
def test_bad_mixes_name_their_key(section, key):
    with pytest.raises(drivers.DriverConfigError, match=key):
        drivers.resolve(section)


def test_presets_resolve_and_draw_in_their_ranges():
    rng = np.random.default_rng(0)
    for preset in drivers.PRESETS:
        mix = drivers.resolve({"preset": preset})
        if mix is None:
            continue
        pool = [drivers.draw(mix, rng, 5.0) for _ in range(400)]
        share = np.mean([d.cooperation == 0.0 for d in pool])
        assert abs(share - mix["non_yielding_fraction"]) < 0.08
        for d in pool:
            assert mix["time_headway_s"][0] <= d.time_headway_s <= mix["time_headway_s"][1]


def test_traffic_given_alone_means_itself_not_the_mixture():
    assert make("cut-in").config["condition"] == "mixture"
    for given in ({"density": "high"}, {"obstacle": True},
                  {"traffic": {"drivers": {"preset": "highway-env"}}}):  # fmt: skip
        env = make("cut-in", given)
        env.reset(seed=1)
        assert env.config["condition"] is None and env.episode_condition is None
    env = make("cut-in", {"density": "high", "condition": "platoon"})
    env.reset(seed=1)
    assert env.episode_condition == "platoon"


@pytest.mark.parametrize("scenario", ["cut-in", "cut-out"])
def test_the_non_yielding_stream_mixes_drivers_who_never_yield_and_who_yield_at_once(scenario):
    """non-yielding-heavy: once its scene is set, the target lane beside the ego holds a
    dense stream (no gap wider than 0.6 s at its speed) of drivers with c = 0 or c = 1."""
    env = make(scenario, {"condition": "non-yielding-heavy"})
    kinds: list[float] = []
    for seed in range(4):
        env.reset(seed=seed)
        while env._situation_at is not None:
            env.step(encode(LANE_KEEP, 0))
        lay, ego = env.layout, env.vehicle
        lane = lay.lane_ids[ego.lane_index] + lay.goal_direction
        hidden = env.hidden_drivers()
        x0 = float(ego.position[0])
        stream = sorted(
            (float(v.position[0]), float(v.speed), hidden[v.vid]["cooperation"])
            for v in env.road.vehicles
            if v is not ego
            and lay.lane_ids.get(v.lane_index) == lane
            and x0 - 300.0 < v.position[0] < x0
        )
        assert len(stream) >= 10
        for (x_back, speed, _), (x_front, _, _) in zip(stream, stream[1:], strict=False):
            assert x_front - x_back <= 5.0 + speed * 0.6 + 1.0
        kinds += [c for *_, c in stream]
    assert set(kinds) == {0.0, 1.0}
