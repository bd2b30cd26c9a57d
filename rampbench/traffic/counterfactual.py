"""The traffic of one lane change as it would have been without the ego.

At a lane change's start the scenario copies its road and traffic — every vehicle, the
traffic's random state, the spawning bookkeeping — leaving the ego out, and advances the
copy in lockstep with the real simulation (the same simulation steps, the same window
maintenance around the real ego's position) until 5 s after the change completes. The
speeds of the same vehicles in both give the counterfactual ΔV of
:mod:`rampbench.metrics`: what the ego's own manoeuvre did to the target lane, with the
background (vehicles that slow anyway, e.g. to take the exit) taken out.
"""

from __future__ import annotations

import copy

import numpy as np

from rampbench.traffic.flow import StationaryVehicle, Traffic

COLUMNS = ("t0", "t", "vid", "x", "lane_id", "speed")  # t0: the change's start time


class Counterfactual:
    """A copy of ``road`` and ``traffic`` without ``ego``, stepped alongside the real one."""

    def __init__(self, road, traffic: Traffic, ego, lane_ids: dict, t0: float) -> None:
        # share what never changes during an episode (the road network, the layout); the
        # ego maps to nothing
        memo: dict[int, object] = {
            id(road.network): road.network,
            id(traffic.layout): traffic.layout,
        }
        memo[id(ego)] = None
        everyone = road.vehicles
        road.vehicles = [v for v in everyone if v is not ego]
        try:
            self.road, self.traffic = copy.deepcopy((road, traffic), memo)
        finally:
            road.vehicles = everyone
        self.traffic.ego = None
        self.road.invalidate()
        self.lane_ids = lane_ids
        self.t0 = float(t0)
        self.t = float(t0)
        self.t_end: float | None = None  # when the change completed
        self.rows: list[tuple[float, ...]] = []
        self.record()

    def step(self, dt: float) -> None:
        self.road.act()
        self.road.step(dt)
        self.t = round(self.t + dt, 9)

    def maintain(self, ego_x: float) -> None:
        """The window follows the real ego, so vehicles enter and leave as in reality."""
        self.traffic.maintain(ego_x)

    def record(self) -> None:
        for v in self.road.vehicles:
            if isinstance(v, StationaryVehicle):
                continue
            self.rows.append(
                (self.t0, self.t, v.vid, float(v.position[0]), self.lane_ids.get(v.lane_index, -1),
                 float(v.speed))
            )  # fmt: skip

    def table(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=float).reshape(-1, len(COLUMNS))
