"""The shared planner and the PID loops of the ego."""

import numpy as np
import pytest
from highway_env.road.lane import StraightLane

from rampbench.control import PIDVehicle, WaypointPlanner, decode, encode
from rampbench.control.planner import LANE_CHANGE, LANE_KEEP, SAFE
from rampbench.scenarios.fast_road import FastRoad, FastRoadNetwork


def _two_lane_road():
    net = FastRoadNetwork()
    for i in range(2):
        net.add_lane("a", "b", StraightLane([0, 4.0 * i], [2000, 4.0 * i], speed_limit=30))
    return FastRoad(network=net, np_random=np.random.default_rng(0))


def _drive(ego, road, seconds, dt=0.1):
    lat, speed = [], []
    for _ in range(int(seconds / dt)):
        road.act()
        road.step(dt)
        _, r = road.network.get_lane(ego.target_lane_index).local_coordinates(ego.position)
        lat.append(r)
        speed.append(ego.speed)
    return np.array(lat), np.array(speed)


@pytest.mark.parametrize("lookahead", [15.0, 30.0, 50.0])
def test_lane_change_settles_within_03_m(lookahead):
    road = _two_lane_road()
    ego = PIDVehicle(road, [10.0, 0.0], 0.0, 20.0)
    road.vehicles.append(ego)
    ego.set_command(("a", "b", 1), lookahead, 20.0)
    # pure pursuit: the lateral error decays with time constant lookahead / speed (<= 2.5 s)
    lat, _ = _drive(ego, road, 12.0)
    assert abs(lat[0]) > 3.0  # it started one lane away
    assert np.all(np.abs(lat[-20:]) < 0.3)  # settled over the last 2 s
    assert ego.lane_index == ("a", "b", 1)


def test_speed_tracking_error_below_05_in_free_flow():
    road = _two_lane_road()
    ego = PIDVehicle(road, [10.0, 0.0], 0.0, 15.0)
    road.vehicles.append(ego)
    ego.set_command(("a", "b", 0), 30.0, 25.0)
    _, speed = _drive(ego, road, 10.0)
    assert np.all(np.abs(speed[-30:] - 25.0) < 0.5)
    ego.set_command(("a", "b", 0), 30.0, 12.0)
    _, speed = _drive(ego, road, 10.0)
    assert np.all(np.abs(speed[-30:] - 12.0) < 0.5)
    assert speed.min() >= 0.0


def test_planner_classes():
    planner = WaypointPlanner()
    for upper in (LANE_KEEP, LANE_CHANGE):
        cmds = [planner.command(encode(upper, lower), 20.0, 30.0) for lower in range(3)]
        # danger -> moderate -> safe: shorter lookahead, lower target speed
        assert cmds[0].lookahead_m > cmds[1].lookahead_m > cmds[2].lookahead_m
        assert cmds[0].target_speed > cmds[1].target_speed > cmds[2].target_speed
        assert all(c.change_lane == (upper == LANE_CHANGE) for c in cmds)
    assert decode(encode(LANE_CHANGE, SAFE)) == (LANE_CHANGE, SAFE)
    stop = planner.command(encode(LANE_KEEP, SAFE), 2.0, 30.0)
    assert stop.target_speed == 0.0  # "wait" slows to a standstill, never reverses
