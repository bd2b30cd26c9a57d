"""The shared planner and the PID loops of the ego."""

import numpy as np
import pytest
from highway_env.road.lane import StraightLane
from highway_env.vehicle.kinematics import Vehicle

from rampbench.control import WaypointPlanner, decode, encode
from rampbench.control.following import acceleration_ceiling
from rampbench.control.following import default_config as following_config
from rampbench.control.planner import LANE_CHANGE, LANE_KEEP, SAFE
from rampbench.road.fast_road import FastRoad, FastRoadNetwork
from rampbench.vehicle.ego import PIDVehicle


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
        cmds = [planner.command(encode(upper, lower), 20.0, 30.0, 22.0) for lower in range(3)]
        # danger -> moderate -> safe: shorter lookahead, lower desired speed, longer headway
        assert cmds[0].lookahead_m > cmds[1].lookahead_m > cmds[2].lookahead_m
        assert cmds[0].target_speed > cmds[1].target_speed > cmds[2].target_speed
        assert cmds[0].headway_s < cmds[1].headway_s < cmds[2].headway_s
        assert all(c.change_lane == (upper == LANE_CHANGE) for c in cmds)
        assert cmds[1].target_speed == 22.0  # moderate: the target lane's pace
    assert decode(encode(LANE_CHANGE, SAFE)) == (LANE_CHANGE, SAFE)
    stop = planner.command(encode(LANE_KEEP, SAFE), 2.0, 30.0, 4.0)
    assert stop.target_speed == 0.0  # "drop back" slows to a standstill, never reverses
    free = planner.command(encode(LANE_KEEP, 1), 20.0, 30.0, None)
    assert free.target_speed == 30.0  # no target lane or nobody in it: the speed limit


def test_action_mask_masks_lane_change_only():
    from rampbench.control.planner import CHANGE_ACTIONS, N_ACTIONS, action_mask

    assert action_mask(True).tolist() == [1] * N_ACTIONS
    closed = action_mask(False)
    assert closed.dtype == np.int8 and closed.sum() == N_ACTIONS - len(CHANGE_ACTIONS)
    assert all(decode(a)[0] == LANE_CHANGE for a in np.flatnonzero(closed == 0))


class _ScriptedLeader(Vehicle):
    """A leader that cruises, then brakes at ``decel`` from ``t_brake`` to ``v_end``."""

    def __init__(self, road, position, speed, t_brake, decel, v_end):
        super().__init__(road, position, 0.0, speed)
        self.t, self.t_brake, self.decel, self.v_end = 0.0, t_brake, decel, v_end

    def act(self, action=None):
        braking = self.t >= self.t_brake and self.speed > self.v_end
        self.action = {"steering": 0.0, "acceleration": -self.decel if braking else 0.0}

    def step(self, dt):
        super().step(dt)
        self.speed = max(self.speed, 0.0)
        self.t += dt


@pytest.mark.parametrize("headway_class", [0, 1, 2])
def test_lane_keep_behind_a_braking_leader_never_rear_ends(headway_class):
    """200 seeded episodes per class: a leader at about the ego's speed, between the
    class's headway and 60 m ahead, brakes at 2-6 m/s² (the traffic's hardest) to
    0-15 m/s at a random time; the ego sees it 0.2 s late with
    0.5 m / 0.3 m/s noise (worse than the Kalman-filtered V2V view) and keeps its lane
    through car following alone, desired speed the speed limit."""
    cfg = following_config()
    planner = WaypointPlanner()
    cmd_headway = [planner.command(encode(LANE_KEEP, k), 20.0, 30.0).headway_s for k in range(3)]
    min_gap = np.inf
    for seed in range(200):
        rng = np.random.default_rng(seed)
        road = _two_lane_road()
        v0 = float(rng.uniform(15.0, 30.0))
        ego = PIDVehicle(road, [10.0, 0.0], 0.0, v0)
        start_gap = rng.uniform(max(10.0, cmd_headway[headway_class] * v0), 60.0)
        leader = _ScriptedLeader(
            road, [15.0 + start_gap, 0.0], v0 + float(rng.uniform(-3.0, 3.0)),
            float(rng.uniform(0.0, 8.0)), float(rng.uniform(2.0, 6.0)),
            float(rng.uniform(0.0, 15.0)),
        )  # fmt: skip
        road.vehicles += [ego, leader]
        cmd = planner.command(encode(LANE_KEEP, headway_class), v0, 30.0, None)
        ego.set_command(("a", "b", 0), cmd.lookahead_m, 30.0, cmd.headway_s)
        history = []
        for _ in range(200):  # 20 s
            history.append((leader.position[0], leader.speed))
            seen_x, seen_v = history[max(0, len(history) - 3)]  # 0.2 s late
            view = {
                "rel_x": np.array([seen_x + rng.normal(0, 0.5) - ego.position[0]]),
                "rel_y": np.zeros(1),
                "lane": np.zeros(1, int),
                "announced": np.zeros(1, int),
                "speed": np.array([max(0.0, seen_v + rng.normal(0, 0.3))]),
            }
            ego.acceleration_ceiling = acceleration_ceiling(
                ego.speed, 30.0, ego.headway, view, 0, 0, None, cfg
            )
            road.act()
            road.step(0.1)
            gap = leader.position[0] - ego.position[0] - 5.0
            min_gap = min(min_gap, gap)
            assert gap > 0.0 and not ego.crashed, f"seed {seed}: rear-end"
    assert min_gap < 10.0  # the scenarios were tight enough to test something


def test_car_following_stops_before_a_lane_end():
    cfg = following_config()
    road = _two_lane_road()
    ego = PIDVehicle(road, [10.0, 0.0], 0.0, 25.0)
    road.vehicles.append(ego)
    ego.set_command(("a", "b", 0), 30.0, 30.0)
    end_x = 200.0
    empty = {k: np.zeros(0) for k in ("rel_x", "rel_y", "speed")}
    empty |= {"lane": np.zeros(0, int), "announced": np.zeros(0, int)}
    for _ in range(300):
        ego.acceleration_ceiling = acceleration_ceiling(
            ego.speed, 30.0, 1.5, empty, 0, 0, end_x - ego.position[0], cfg
        )
        road.act()
        road.step(0.1)
    assert ego.speed < 0.1
    assert end_x - cfg["stop_margin_m"] - 3.0 < ego.position[0] + ego.LENGTH / 2 < end_x


def _numpy_ceiling(v, v0, headway, view, lane, target_lane, to_lane_end, c):
    """The car-following rules as numpy code (the kernels' first version): the oracle."""
    import math

    def idm(gap, v_lead):
        root = 2.0 * math.sqrt(c["a_max"] * c["b_comfort"])
        s_star = c["min_gap_m"] + max(0.0, v * headway + v * (v - v_lead) / root)
        free = 1.0 - (max(v, 0.0) / max(v0, 0.1)) ** c["delta"]
        return float(c["a_max"] * (free - (s_star / max(gap, 0.1)) ** 2))

    ceiling = math.inf
    rel_x = view["rel_x"]
    for ln in {lane, target_lane}:
        entering = (view["announced"] == ln) & (view["speed"] > 2.0)
        ahead = ((view["lane"] == ln) | entering) & (rel_x > 0.0)
        if ahead.any():
            k = int(np.argmin(np.where(ahead, rel_x, np.inf)))
            ceiling = min(ceiling, idm(float(rel_x[k] - 5.0), float(view["speed"][k])))
    close = (
        (np.abs(view["rel_y"]) < c["lateral_clearance_m"])
        & (rel_x > 0.0)
        & (rel_x < 5.0 + c["pass_lookahead_m"])
    )
    if close.any():
        ceiling = min(ceiling, c["a_max"] * (c["pass_speed"] - v))
    if to_lane_end is not None:
        threshold = c["stop_decel"] if target_lane == lane else c["emergency_decel"]
        room = to_lane_end - c["stop_margin_m"]
        needed = v * v / (2.0 * room) if room > 0.5 else math.inf
        brake = -1e3 if room <= 0.5 else (-needed if needed > threshold else math.inf)
        ceiling = min(ceiling, brake)
    return ceiling


def test_compiled_car_following_equals_the_numpy_rules():
    """The kernels give the numpy rules' ceiling to the bit, on random views."""
    cfg = following_config()
    rng = np.random.default_rng(0)
    for _ in range(3000):
        n = int(rng.integers(0, 25))
        view = {
            "rel_x": rng.uniform(-60, 80, n),
            "rel_y": rng.uniform(-6, 6, n),
            "lane": rng.integers(0, 3, n),
            "announced": rng.integers(0, 3, n),
            "speed": rng.uniform(0, 35, n) * (rng.random(n) > 0.1),
        }
        v, v0, headway = float(rng.uniform(0, 35)), float(rng.uniform(0, 35)), 1.5
        lane = int(rng.integers(0, 3))
        target = int(rng.integers(0, 3)) if rng.random() < 0.4 else lane
        end = float(rng.uniform(-5, 300)) if rng.random() < 0.5 else None
        expected = _numpy_ceiling(v, v0, headway, view, lane, target, end, cfg)
        got = acceleration_ceiling(v, v0, headway, view, lane, target, end, cfg)
        assert np.float64(got).tobytes() == np.float64(expected).tobytes()


class _PythonPIDVehicle(PIDVehicle):
    """The ego's controller as Python (before it was compiled): the oracle."""

    def act(self, action=None):
        from highway_env import utils

        if self.crashed:
            return
        self.follow_road()
        lane = self.road.network.get_lane(self.target_lane_index)
        s, _ = lane.local_coordinates(self.position)
        dx, dy = lane.position(s + self.lookahead, 0.0) - self.position
        heading_error = utils.wrap_to_pi(np.arctan2(dy, dx) - self.heading)
        heading_rate = _python_pid(self.lateral_pid.loop, float(heading_error), self.dt)
        slip = np.arcsin(
            min(max(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate, -1), 1)
        )
        limit = self.MAX_STEERING_ANGLE
        steering = float(min(max(np.arctan(2 * np.tan(slip)), -limit), limit))
        acceleration = _python_pid(self.speed_pid.loop, self.target_speed - self.speed, self.dt)
        acceleration = max(
            min(acceleration, self.acceleration_ceiling), -self.config["max_deceleration"]
        )
        acceleration = max(acceleration, -self.speed / self.dt)
        self.action = {"steering": steering, "acceleration": float(acceleration)}


def _python_pid(loop, error, dt):
    kp, ki, kd, limit, lo, hi, integral, previous, has_previous = loop.tolist()
    integral = min(max(integral + error * dt, -limit), limit)
    derivative = 0.0 if not has_previous else (error - previous) / dt
    loop[6:] = integral, error, 1.0
    return min(max(kp * error + ki * integral + kd * derivative, lo), hi)


@pytest.mark.parametrize("lanes", ["straight", "sine", "circular"])
def test_compiled_controller_equals_python_to_the_bit(lanes):
    """Steering, throttle and the whole trajectory of the compiled ego controller equal
    the Python one's to the bit over lane changes, a lane's end (follow_road) and speed
    changes, on the lane kinds it projects itself (straight, sine) and on one it takes
    the waypoint of from the lane object (circular)."""
    from highway_env.road.lane import CircularLane, SineLane

    def road_of():
        net = FastRoadNetwork(fast=False)
        for i in range(2):
            if lanes == "sine":
                lane = SineLane([0, 4.0 * i], [300, 4.0 * i], 2.0, 0.02, 0.3)
            elif lanes == "circular":
                lane = CircularLane([0, 0], 200.0 + 4.0 * i, -np.pi / 2, 0.5, clockwise=True)
            else:
                lane = StraightLane([0, 4.0 * i], [300, 4.0 * i], speed_limit=30)
            net.add_lane("a", "b", lane)
            net.add_lane("b", "c", StraightLane(lane.position(lane.length, 0), [2000, 4.0 * i]))
        return FastRoad(network=net, np_random=np.random.default_rng(0))

    runs = []
    for cls in (PIDVehicle, _PythonPIDVehicle):
        road = road_of()
        start = road.network.get_lane(("a", "b", 0)).position(10.0, 0.0)
        ego = cls(road, start, road.network.get_lane(("a", "b", 0)).heading_at(10.0), 18.0)
        road.vehicles.append(ego)
        rows = []
        for k in range(250):
            if k % 40 == 0:  # a new command: the other lane, another speed and lookahead
                lane = ego.lane_index[:2] + ((k // 40) % 2,)
                ego.set_command(lane, 15.0 + k % 30, 12.0 + (k % 7) * 3.0)
            ego.acceleration_ceiling = 1.5 if k % 50 > 40 else float("inf")
            road.act()
            road.step(0.1)
            rows.append((*ego.position, ego.heading, ego.speed, *ego.action.values()))
        runs.append((np.array(rows), ego.target_lane_index))
    (compiled, lane_compiled), (python, lane_python) = runs
    assert lane_compiled == lane_python and lane_compiled[0] == "b"  # followed the road
    np.testing.assert_array_equal(compiled, python)
