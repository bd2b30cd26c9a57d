"""Road networks of the two ramp scenarios.

World frame: x along the main road, y to the right (highway-env draws y downwards);
main lanes have ids 0 (leftmost) to n-1, the ramp / auxiliary lane has id n.

cut-in::

    a ======================= b ============ c =================== d   main lanes 0..n-1
                            __/ accel lane  |X  (obstacle at the lane end)
    j ____________ k ______/ converging

cut-out::

    a ======================== b ========== c ================== d   main lanes 0..n-1
                                 decel lane  \\__ exit ramp __ x ___ y
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, LineType, SineLane, StraightLane
from highway_env.road.road import LaneIndex
from highway_env.vehicle.objects import Obstacle

from rampbench.road.fast_road import FastRoad, FastRoadNetwork

C, S, N = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
W = StraightLane.DEFAULT_WIDTH


@dataclass
class Layout:
    """What the environment needs to know about a built road."""

    scenario: str
    n_main: int
    x_start: float  # upstream end of the main road
    x_end: float  # downstream end of the main road
    zone: tuple[float, float]  # merge (acceleration lane) or diverge (deceleration lane)
    goal_direction: int  # +1: toward higher lane ids (cut-out), -1: lower (cut-in)
    goal_lanes: frozenset[int]  # lane ids that count as reached
    lane_ids: dict[LaneIndex, int]
    main_roads: list[tuple[str, str, float, float]]  # (from, to, x0, x1) of main segments
    ego_lane: LaneIndex
    ego_s: float
    ego_speed: float
    goal_x: float | None = None  # cut-in: x to reach on a main lane
    exit_lanes: tuple[LaneIndex, ...] = ()  # cut-out: (ramp lane, lane after it)
    exit_success_s: float = 50.0
    dead_ends: dict[int, float] = field(default_factory=dict)  # lane id -> x where it ends

    def main_lane_at(self, lane_id: int, x: float) -> tuple[LaneIndex, float] | None:
        """(lane index, longitudinal coordinate) of main lane ``lane_id`` at ``x``."""
        for _from, _to, x0, x1 in self.main_roads:
            if x0 <= x < x1:
                return (_from, _to, lane_id), x - x0
        return None


def _straight(net, _from, _to, x0, x1, y, lines, limit, forbidden=False) -> StraightLane:
    lane = StraightLane([x0, y], [x1, y], line_types=lines, speed_limit=limit, forbidden=forbidden)
    net.add_lane(_from, _to, lane)
    return lane


def _main_lines(i: int, n: int, right_open: bool) -> list:
    left = C if i == 0 else S
    right = (S if right_open else C) if i == n - 1 else N
    return [left, right]


def cut_in(config: dict, fast: bool, np_random) -> tuple[FastRoad, Layout]:
    """Main road with an on-ramp: approach, converging section, acceleration lane."""
    n = int(config["lanes"])
    g = config["geometry"]["cut_in"]
    limit, ramp_limit = config["main_speed_limit"], config["ramp_speed_limit"]
    x0 = -float(g["upstream"])
    xk = float(g["approach"])
    xb = xk + g["converge"]
    xc = xb + g["accel_lane"]
    xd = xc + g["after"]
    net = FastRoadNetwork(fast=fast)
    lane_ids: dict[LaneIndex, int] = {}
    roads = [("a", "b", x0, xb), ("b", "c", xb, xc), ("c", "d", xc, xd)]
    for _from, _to, s0, s1 in roads:
        for i in range(n):
            _straight(net, _from, _to, s0, s1, i * W, _main_lines(i, n, _from == "b"), limit)
            lane_ids[(_from, _to, i)] = i
    amplitude = 3.25
    y_acc = n * W
    y_app = y_acc + 2 * amplitude
    _straight(net, "j", "k", 0.0, xk, y_app, [C, C], ramp_limit)
    # The converging section is where ramp traffic speeds up: main-road limit.
    net.add_lane(
        "k",
        "b",
        SineLane(
            [xk, y_acc + amplitude],
            [xb, y_acc + amplitude],
            amplitude,
            np.pi / (xb - xk),
            np.pi / 2,
            line_types=[C, C],
            speed_limit=limit,
        ),
    )
    # Forbidden: IDM/MOBIL traffic never changes *into* the acceleration lane.
    accel = _straight(net, "b", "c", xb, xc, y_acc, [S, C], limit, forbidden=True)
    for index in (("j", "k", 0), ("k", "b", 0), ("b", "c", n)):
        lane_ids[index] = n
    road = FastRoad(
        network=net, np_random=np_random, fast=fast, neighbour_vehicles_connected_lanes=True
    )
    road.objects.append(Obstacle(road, accel.position(accel.length, 0.0)))
    layout = Layout(
        scenario="cut-in",
        n_main=n,
        x_start=x0,
        x_end=xd,
        zone=(xb, xc),
        goal_direction=-1,
        goal_lanes=frozenset(range(n)),
        lane_ids=lane_ids,
        main_roads=roads,
        ego_lane=("j", "k", 0),
        ego_s=float(g["ego_start"]),
        ego_speed=float(config["ego_speed"]["cut-in"]),
        goal_x=xc + float(g["goal_after_accel_lane"]),
        dead_ends={n: xc},  # the ramp lane (approach, converging, acceleration) ends at c
    )
    return road, layout


def cut_out(config: dict, fast: bool, np_random) -> tuple[FastRoad, Layout]:
    """Main road with a deceleration lane and a curved exit ramp."""
    n = int(config["lanes"])
    g = config["geometry"]["cut_out"]
    limit, ramp_limit = config["main_speed_limit"], config["ramp_speed_limit"]
    x0 = -float(g["upstream"])
    xb = float(g["to_diverge"])
    xc = xb + g["decel_lane"]
    xd = xc + g["after"]
    net = FastRoadNetwork(fast=fast)
    lane_ids: dict[LaneIndex, int] = {}
    roads = [("a", "b", x0, xb), ("b", "c", xb, xc), ("c", "d", xc, xd)]
    for _from, _to, s0, s1 in roads:
        for i in range(n):
            _straight(net, _from, _to, s0, s1, i * W, _main_lines(i, n, _from == "b"), limit)
            lane_ids[(_from, _to, i)] = i
    y_dec = n * W
    _straight(net, "b", "c", xb, xc, y_dec, [S, C], g["decel_speed_limit"])
    amplitude = float(g["exit_offset"]) / 2
    ramp_len = float(g["exit_curve"])
    ramp: AbstractLane = SineLane(
        [xc, y_dec + amplitude],
        [xc + ramp_len, y_dec + amplitude],
        amplitude,
        np.pi / ramp_len,
        -np.pi / 2,
        line_types=[C, C],
        speed_limit=ramp_limit,
    )
    net.add_lane("c", "x", ramp)
    _straight(
        net,
        "x",
        "y",
        xc + ramp_len,
        xc + ramp_len + g["exit_after"],
        y_dec + 2 * amplitude,
        [C, C],
        ramp_limit,
    )
    for index in (("b", "c", n), ("c", "x", 0), ("x", "y", 0)):
        lane_ids[index] = n
    road = FastRoad(
        network=net, np_random=np_random, fast=fast, neighbour_vehicles_connected_lanes=True
    )
    layout = Layout(
        scenario="cut-out",
        n_main=n,
        x_start=x0,
        x_end=xd,
        zone=(xb, xc),
        goal_direction=+1,
        goal_lanes=frozenset({n}),
        lane_ids=lane_ids,
        main_roads=roads,
        ego_lane=("a", "b", 0),  # lane id set per episode by the environment
        ego_s=float(g["ego_start"]) - x0,
        ego_speed=float(config["ego_speed"]["cut-out"]),
        exit_lanes=(("c", "x", 0), ("x", "y", 0)),
        exit_success_s=float(g["success_along_ramp"]),
    )
    return road, layout


BUILDERS = {"cut-in": cut_in, "cut-out": cut_out}
