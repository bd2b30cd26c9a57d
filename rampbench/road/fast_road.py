"""A highway-env ``Road`` and ``RoadNetwork`` with cheap lane lookup, neighbour search
and collision checks.

Stock highway-env scans every lane of the network for each vehicle's lane lookup,
projects every vehicle onto every searched lane for each neighbour query, and tests
every vehicle pair for collision in Python. Here:

* lane lookup only evaluates lanes whose (padded) bounding box holds the position;
* neighbour search projects all vehicles onto a lane once per simulation step
  (vectorized with numpy) and answers every query of that step from the cache;
* collision checks run highway-env's exact test only on the pairs that pass its own
  spherical pre-check, evaluated for all pairs at once with numpy.

Results are those of stock highway-env up to floating-point rounding. With
``fast=False`` every method falls back to the stock implementation, which the
equivalence test and ``benchmarks/scenario_speed.py`` use.
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Protocol

import numpy as np
from highway_env.road.lane import AbstractLane, SineLane, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.objects import Landmark

# Padding of a lane's bounding box for the lane lookup [m]. A position outside every
# padded box falls back to the full scan, so this only affects speed, never results
# for vehicles on the road.
LOOKUP_PADDING = 8.0


class FastRoadNetwork(RoadNetwork):
    """RoadNetwork whose closest-lane lookup only evaluates nearby lanes."""

    def __init__(self, fast: bool = True) -> None:
        super().__init__()
        self.fast = fast
        self._boxes: list[tuple[float, float, float, float, LaneIndex, AbstractLane]] | None = None

    def add_lane(self, _from: str, _to: str, lane: AbstractLane) -> None:
        super().add_lane(_from, _to, lane)
        self._boxes = None

    def _lane_boxes(self) -> list[tuple[float, float, float, float, LaneIndex, AbstractLane]]:
        if self._boxes is None:
            boxes = []
            for index, lane in self.lanes_dict().items():
                s = np.linspace(0.0, lane.length, 16)
                w = lane.width_at(0.0) / 2
                pts = np.array([lane.position(si, lat) for si in s for lat in (-w, w)], dtype=float)
                lo = pts.min(axis=0) - LOOKUP_PADDING
                hi = pts.max(axis=0) + LOOKUP_PADDING
                boxes.append((lo[0], hi[0], lo[1], hi[1], index, lane))
            self._boxes = boxes
        return self._boxes

    def get_closest_lane_index(
        self, position: np.ndarray, heading: float | None = None
    ) -> LaneIndex:
        if not self.fast:
            return super().get_closest_lane_index(position, heading)
        x, y = float(position[0]), float(position[1])
        best, best_d = None, np.inf
        # Same iteration order as the stock scan, so ties resolve identically.
        for x0, x1, y0, y1, index, lane in self._lane_boxes():
            if x0 <= x <= x1 and y0 <= y <= y1:
                d = lane.distance_with_heading(position, heading)
                if d < best_d:
                    best, best_d = index, d
        if best is None:
            return super().get_closest_lane_index(position, heading)
        return best


def project(lane: AbstractLane, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Longitudinal and lateral coordinates of many positions on one lane."""
    if isinstance(lane, StraightLane):
        delta = positions - lane.start
        s = delta @ lane.direction
        r = delta @ lane.direction_lateral
        if isinstance(lane, SineLane):
            r = r - lane.amplitude * np.sin(lane.pulsation * s + lane.phase)
        return s, r
    coords = np.array([lane.local_coordinates(p) for p in positions], dtype=float)
    return coords[:, 0], coords[:, 1]


class RoadCore(Protocol):
    """What the road asks of a traffic core that drives its vehicles (the compiled one:
    :class:`rampbench.traffic.compiled.CompiledTraffic`); the road room never imports
    traffic, traffic plugs itself in."""

    def write_back_driven(self, state) -> None: ...
    def neighbour_vehicles(self, road, vehicle, lane_index): ...
    def act(self, road) -> None: ...
    def step(self, road, dt: float) -> None: ...


class FastRoad(Road):
    """Road with a per-step neighbour cache and a vectorized collision pre-check."""

    core_state = None  # the compiled core's arrays between steps (see ``vehicles``)

    def __init__(self, *args, fast: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fast = fast
        # the compiled traffic core (traffic.compiled), set by the scenario's
        # Traffic; None: highway-env's per-object act and step
        self.core: RoadCore | None = None
        self.steps = 0
        self._cache_key: tuple[int, int] | None = None
        self._objs: list = []
        self._positions = np.zeros((0, 2))
        self._lane_proj: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._sorted: dict[LaneIndex, tuple[list[float], list]] = {}
        self._offsets: dict[LaneIndex, list[tuple[AbstractLane, float]]] = {}

    # -- the objects, up to date ------------------------------------------------------
    # The compiled core writes the vehicles it drives back into their objects only when
    # something reads them: through ``vehicles`` (or a neighbour query, for the vehicles
    # it returns). Within a decision's simulation steps only the trace's leader lookup
    # reads any, so the full write-back runs about once per decision (traffic upkeep)
    # instead of once per simulation step.
    @property
    def vehicles(self) -> list:
        self.sync()
        return self._vehicles

    @vehicles.setter
    def vehicles(self, value: list) -> None:
        self._vehicles = value

    def sync(self) -> None:
        """Write what the compiled core's last steps did into the vehicle objects."""
        state = self.core_state
        if state is not None and state.stale and self.core is not None:
            self.core.write_back_driven(state)

    def __getstate__(self) -> dict:
        self.sync()  # a copy (a counterfactual) or a pickle gets the current objects
        return self.__dict__

    # -- neighbour search -------------------------------------------------------------
    def invalidate(self) -> None:
        """Forget cached positions (vehicles were added, removed or moved by hand)."""
        self.sync()
        self._cache_key = None
        self.core_state = None

    def vehicles_changed(self) -> None:
        """Vehicles were added or removed (none moved): the compiled core keeps the rows
        of those that stay."""
        self._cache_key = None

    def _refresh(self) -> None:
        key = (self.steps, len(self.vehicles) + len(self.objects))
        if key == self._cache_key:
            return
        self._objs = [o for o in self.vehicles + self.objects if not isinstance(o, Landmark)]
        self._positions = (
            np.array([o.position for o in self._objs], dtype=float)
            if self._objs
            else np.zeros((0, 2))
        )
        self._lane_proj = {}
        self._sorted = {}
        self._cache_key = key

    def _projection(self, lane: AbstractLane) -> tuple[np.ndarray, np.ndarray]:
        """(longitudinal coordinate, on-lane mask) of every object on ``lane``."""
        cached = self._lane_proj.get(id(lane))
        if cached is None:
            s, r = project(lane, self._positions)
            on = (np.abs(r) <= lane.width_at(0.0) / 2 + 1.0) & (
                (s >= -lane.VEHICLE_LENGTH) & (s < lane.length + lane.VEHICLE_LENGTH)
            )
            cached = (s, on)
            self._lane_proj[id(lane)] = cached
        return cached

    def _search_lanes(self, lane_index: LaneIndex) -> list[tuple[AbstractLane, float]]:
        offsets = self._offsets.get(lane_index)
        if offsets is None:
            lane = self.network.get_lane(lane_index)
            offsets = [(lane, 0.0)]
            if self.neighbour_vehicles_connected_lanes:
                _from, _to, _id = lane_index
                for next_lanes in self.network.graph.get(_to, {}).values():
                    if next_lanes:
                        nxt = next_lanes[_id] if _id < len(next_lanes) else next_lanes[0]
                        offsets.append((nxt, lane.length))
                for to_dict in self.network.graph.values():
                    prev_lanes = to_dict.get(_from)
                    if prev_lanes:
                        prv = prev_lanes[_id] if _id < len(prev_lanes) else prev_lanes[0]
                        offsets.append((prv, -prv.length))
            self._offsets[lane_index] = offsets
        return offsets

    def _sorted_on(self, lane_index: LaneIndex) -> tuple[list[float], list]:
        """Objects on a lane (and its connected lanes), sorted by their coordinate on it."""
        cached = self._sorted.get(lane_index)
        if cached is None:
            s_all = np.full(len(self._objs), np.nan)
            for search_lane, offset in self._search_lanes(lane_index):
                s_lane, on = self._projection(search_lane)
                take = on & np.isnan(s_all)  # first lane a vehicle is on wins, as in stock
                s_all[take] = s_lane[take] + offset
            found = np.flatnonzero(~np.isnan(s_all))
            order = found[np.argsort(s_all[found], kind="stable")]
            cached = (s_all[order].tolist(), [self._objs[i] for i in order])
            self._sorted[lane_index] = cached
        return cached

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        if not self.fast:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        core = self._compiled()
        if core is not None:
            found = core.neighbour_vehicles(self, vehicle, lane_index)
            if found is not None:
                return found
        self._refresh()
        s = self.network.get_lane(lane_index).local_coordinates(vehicle.position)[0]
        coords, objs = self._sorted_on(lane_index)
        i = bisect_left(coords, s)  # coords[i:] >= s: ahead; coords[:i] < s: behind
        v_front = next((o for o in objs[i:] if o is not vehicle), None)
        v_rear = next((o for o in reversed(objs[:i]) if o is not vehicle), None)
        return v_front, v_rear

    # -- dynamics and collisions -----------------------------------------------------
    def _compiled(self) -> RoadCore | None:
        # recorded trajectories (drawn when rendering) come from the objects' own step
        return None if self.record_history else self.core

    def act(self) -> None:
        core = self._compiled()
        if core is not None:
            core.act(self)
        else:
            super().act()

    def step(self, dt: float) -> None:
        core = self._compiled()
        if core is not None:
            core.step(self, dt)
            self.steps += 1
            return
        if not self.fast:
            super().step(dt)
            self.steps += 1
            return
        vehicles = self.vehicles
        for vehicle in vehicles:
            vehicle.step(dt)
        self.steps += 1
        n = len(vehicles)
        if n == 0:
            return
        pos = np.array([v.position for v in vehicles], dtype=float)
        diag = np.array([v.diagonal for v in vehicles], dtype=float)
        reach = np.array([v.speed for v in vehicles], dtype=float) * dt
        # highway-env's spherical pre-check of vehicle.handle_collisions(other), for all
        # ordered pairs at once; the exact polygon test then runs on survivors only.
        dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
        near = dist <= (diag[:, None] + diag[None, :]) / 2 + reach[:, None]
        near = np.triu(near, 1)
        objects = self.objects
        if objects:
            opos = np.array([o.position for o in objects], dtype=float)
            odiag = np.array([o.diagonal for o in objects], dtype=float)
            odist = np.linalg.norm(pos[:, None, :] - opos[None, :, :], axis=-1)
            onear = odist <= (diag[:, None] + odiag[None, :]) / 2 + reach[:, None]
        else:
            onear = np.zeros((n, 0), dtype=bool)
        rows = np.flatnonzero(near.any(axis=1) | onear.any(axis=1))
        for i in rows:
            vehicle = vehicles[i]
            for j in np.flatnonzero(near[i]):
                vehicle.handle_collisions(vehicles[j], dt)
            for k in np.flatnonzero(onear[i]):
                vehicle.handle_collisions(objects[k], dt)
