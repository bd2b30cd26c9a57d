"""The Python side of the compiled traffic core (:mod:`rampbench.traffic.kernels`).

Each simulation step the road's objects are gathered into arrays, the kernels run the
IDM/MOBIL decisions, the kinematics, the lane lookup and the collision test for every
traffic vehicle, and the results are written back into the highway-env objects. The
objects stay the one source of truth between steps, so everything else — the ego's PID
vehicle, sensing, traces, rendering, the counterfactual copies — reads and writes them
as before. Vehicles the kernels do not model (the ego, parked vehicles) keep their own
``act`` and ``step``, called in their place in the road's order.

``follow_road`` at a lane's end stays in Python (``RoadNetwork.next_lane``), resolved
before the kernel runs and applied in each vehicle's turn, so the order of decisions is
the stock one.
"""

from __future__ import annotations

from dataclasses import dataclass
from operator import itemgetter

import numpy as np
from highway_env.road.lane import SineLane, StraightLane
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, Obstacle

from rampbench.traffic import kernels as k
from rampbench.traffic.collisions import collide


class LaneTable:
    """The network's lanes as arrays, in its iteration order."""

    def __init__(self, network: RoadNetwork) -> None:
        keys, lanes = [], []
        for _from, to_dict in network.graph.items():
            for _to, road_lanes in to_dict.items():
                for _id, lane in enumerate(road_lanes):
                    keys.append((_from, _to, _id))
                    lanes.append(lane)
        self.keys = keys
        self.lanes = lanes
        self.index = {key: i for i, key in enumerate(keys)}
        n = len(lanes)
        lf = np.zeros((n, k.N_LF))
        li = np.zeros((n, k.N_LI), dtype=np.int64)
        search = np.full((n, k.MAX_SEARCH), -1, dtype=np.int64)
        offsets = np.zeros((n, k.MAX_SEARCH))
        roads = {key[:2]: r for r, key in enumerate(dict.fromkeys(key[:2] for key in keys))}
        for i, (key, lane) in enumerate(zip(keys, lanes, strict=True)):
            if not isinstance(lane, StraightLane):  # SineLane is a StraightLane
                raise NotImplementedError(f"compiled traffic: no {type(lane).__name__}")
            sine = isinstance(lane, SineLane)
            limit = np.nan if lane.speed_limit is None else lane.speed_limit
            lf[i] = (
                lane.start[0], lane.start[1], lane.direction[0], lane.direction[1],
                lane.direction_lateral[0], lane.direction_lateral[1], lane.heading,
                lane.length, lane.width, lane.amplitude if sine else 0.0,
                lane.pulsation if sine else 0.0, lane.phase if sine else 0.0, limit,
            )  # fmt: skip
            _from, _to, _id = key
            count = len(network.graph[_from][_to])
            side_a = self.index[(_from, _to, _id - 1)] if _id > 0 else -1
            side_b = self.index[(_from, _to, _id + 1)] if _id < count - 1 else -1
            found = [(i, 0.0)] + _connected(network, key, lane)
            if len(found) > k.MAX_SEARCH:
                raise NotImplementedError("compiled traffic: too many connected lanes")
            for j, (lane_key, offset) in enumerate(found):
                search[i, j] = lane_key if isinstance(lane_key, int) else self.index[lane_key]
                offsets[i, j] = offset
            li[i] = (int(sine), int(lane.forbidden), roads[key[:2]], side_a, side_b, len(found))
        self.lf, self.li, self.search, self.offsets = lf, li, search, offsets


def _connected(network: RoadNetwork, key, lane) -> list[tuple[tuple, float]]:
    """Road.neighbour_vehicles' connected next / previous lanes and their offsets."""
    _from, _to, _id = key
    found = []
    for _next, next_lanes in network.graph.get(_to, {}).items():
        if _id < len(next_lanes):
            found.append(((_to, _next, _id), lane.length))
        elif next_lanes:
            found.append(((_to, _next, 0), lane.length))
    for _prev, to_dict in network.graph.items():
        if _from in to_dict:
            prev_lanes = to_dict[_from]
            j = _id if _id < len(prev_lanes) else 0
            if prev_lanes:
                found.append(((_prev, _from, j), -prev_lanes[j].length))
    return found


def _constants() -> np.ndarray:
    c = np.zeros(k.N_C)
    c[k.C_ACC_MAX] = IDMVehicle.ACC_MAX
    c[k.C_TAU_PURSUIT] = ControlledVehicle.TAU_PURSUIT
    c[k.C_KP_LATERAL] = ControlledVehicle.KP_LATERAL
    c[k.C_KP_HEADING] = ControlledVehicle.KP_HEADING
    c[k.C_MAX_STEERING] = ControlledVehicle.MAX_STEERING_ANGLE
    c[k.C_MAX_SPEED] = Vehicle.MAX_SPEED
    c[k.C_MIN_SPEED] = Vehicle.MIN_SPEED
    return c


CONSTANTS = _constants()


class CompiledTraffic:
    """Runs ``Road.act`` and ``Road.step`` of one road through the kernels.

    ``kinds`` maps the vehicle classes the kernels model to their kind (exact classes:
    a subclass may override what the kernel computes)."""

    def __init__(self, network: RoadNetwork, kinds: dict[type, int]) -> None:
        self.network = network
        self.kinds = kinds
        self.table = LaneTable(network)
        self._lane_ids: np.ndarray | None = None  # the scenario's lane id per table lane

    def __deepcopy__(self, memo) -> CompiledTraffic:
        # holds no per-episode state: a copied road (a counterfactual) shares it
        return self

    # -- gather / scatter ---------------------------------------------------------------
    def _static(self, v) -> tuple[list[float], list[int]]:
        """The columns that never change for one object (cached on the object)."""
        cached = getattr(v, "_core_static", None)
        if cached is not None:
            return cached
        kind = self.kinds.get(type(v), k.PYTHON)
        if kind == k.PYTHON and isinstance(v, Vehicle) and type(v).step is Vehicle.step:
            kind = k.KINEMATIC
        if kind in (k.IDM, k.MERGING) and v.route:
            raise NotImplementedError("compiled traffic: vehicles with a route")
        if isinstance(v, Landmark) or not v.solid:
            raise NotImplementedError("compiled traffic: non-solid objects")
        floats = [0.0] * k.N_EF
        ints = [0] * k.N_EI
        floats[k.DELTA] = float(getattr(v, "DELTA", IDMVehicle.DELTA))
        floats[k.LENGTH], floats[k.WIDTH] = float(v.LENGTH), float(v.WIDTH)
        floats[k.DIAGONAL] = float(v.diagonal)
        floats[k.BRAKE_IMPOSED] = float(getattr(v, "LANE_CHANGE_MAX_BRAKING_IMPOSED", 0.0))
        floats[k.LC_DELAY] = float(getattr(v, "LANE_CHANGE_DELAY", 0.0))
        floats[k.MIN_ACC_GAIN] = float(getattr(v, "LANE_CHANGE_MIN_ACC_GAIN", 0.0))
        floats[k.POLITENESS] = float(getattr(v, "POLITENESS", 0.0))
        # the driver's own IDM parameters (instance attributes of a traffic.drivers
        # driver, the class constants of a stock one) and its cooperation
        floats[k.TIME_WANTED] = float(getattr(v, "TIME_WANTED", IDMVehicle.TIME_WANTED))
        floats[k.DISTANCE_WANTED] = float(getattr(v, "DISTANCE_WANTED", IDMVehicle.DISTANCE_WANTED))
        floats[k.COMFORT_ACC] = float(getattr(v, "COMFORT_ACC_MAX", IDMVehicle.COMFORT_ACC_MAX))
        floats[k.COMFORT_DEC] = float(getattr(v, "COMFORT_ACC_MIN", IDMVehicle.COMFORT_ACC_MIN))
        driver = getattr(v, "driver", None)
        floats[k.COOPERATION] = -1.0 if driver is None else driver.cooperation
        floats[k.REACTION] = 0.0 if driver is None else driver.reaction_s
        ints[k.VID] = int(getattr(v, "vid", -1))
        ints[k.KIND] = kind
        ints[k.IS_VEHICLE] = int(isinstance(v, Vehicle))
        ints[k.IS_CONTROLLED] = int(isinstance(v, ControlledVehicle))
        ints[k.SOLID] = int(v.solid)
        ints[k.IS_OBSTACLE] = int(isinstance(v, Obstacle))
        ints[k.CHECK_COLLISIONS] = int(v.check_collisions)
        ints[k.COLLIDABLE] = int(v.collidable)
        ints[k.LANE_CHANGE] = int(getattr(v, "enable_lane_change", False))
        v._core_static = (floats, ints)
        return v._core_static

    def _row(self, v, ef_row: np.ndarray, ei_row: np.ndarray) -> None:
        """Write one object's state into its rows."""
        floats, ints = self._static(v)
        floats[k.X], floats[k.Y] = v.position
        floats[k.HEADING] = v.heading
        floats[k.SPEED] = v.speed
        floats[k.TARGET_SPEED] = getattr(v, "target_speed", 0.0) or 0.0
        floats[k.TIMER] = getattr(v, "timer", 0.0)
        floats[k.WATCH_T] = getattr(v, "watch_t", 0.0)
        ints[k.WATCH] = getattr(v, "watch_vid", -1)
        action = getattr(v, "action", None)
        if isinstance(action, dict):
            floats[k.STEER] = action.get("steering", 0.0)
            floats[k.ACC] = action.get("acceleration", 0.0)
        impact = v.impact
        if impact is not None:
            floats[k.IMPACT_X], floats[k.IMPACT_Y] = impact
        index = self.table.index
        ints[k.HAS_IMPACT] = int(impact is not None)
        ints[k.LANE] = index.get(v.lane_index, -1) if ints[k.IS_VEHICLE] else -1
        target = getattr(v, "target_lane_index", None)
        ints[k.TARGET_LANE] = index.get(target, -1) if target is not None else -1
        ints[k.CRASHED] = int(v.crashed)
        ef_row[:] = floats
        ei_row[:] = ints

    def _acted(self, v, ef_row: np.ndarray, ei_row: np.ndarray) -> None:
        """What a vehicle's own ``act`` writes into its rows: its action and target lane
        (highway-env's act decides; the step moves)."""
        action = v.action
        if isinstance(action, dict):
            ef_row[k.STEER] = action.get("steering", 0.0)
            ef_row[k.ACC] = action.get("acceleration", 0.0)
        target = getattr(v, "target_lane_index", None)
        ei_row[k.TARGET_LANE] = self.table.index.get(target, -1) if target is not None else -1

    def _state(self, road, read_own: bool = True) -> _RoadState:
        """The road's arrays, kept from step to step. Rows of objects that stay are kept
        when vehicles enter or leave; ``FastRoad.invalidate`` (objects moved by hand)
        drops them all. Rows of vehicles with their own ``act`` (the ego) are read again
        every time (``read_own``)."""
        entities = road._vehicles + road.objects  # (not ``vehicles``: no write-back)
        state = road.core_state
        ids = tuple(map(id, entities))  # (the state keeps its objects alive: ids are unique)
        if state is None or state.ids != ids:
            n = len(entities)
            ef = np.zeros((n, k.N_EF))
            ei = np.zeros((n, k.N_EI), dtype=np.int64)
            # (the old state keeps its objects alive, so no new object has an old id)
            kept = state.rows if state is not None else {}
            for row, v in enumerate(entities):
                old = kept.get(id(v))
                if old is None:
                    self._row(v, ef[row], ei[row])
                else:
                    ef[row], ei[row] = state.ef[old], state.ei[old]  # type: ignore[union-attr]
            n_vehicles = len(road._vehicles)
            own = [r for r in range(n_vehicles) if ei[r, k.KIND] in (k.PYTHON, k.KINEMATIC)]
            driven = np.setdiff1d(np.arange(n_vehicles), own)
            rows = {id(v): row for row, v in enumerate(entities)}
            state = _RoadState(entities, ids, n_vehicles, ef, ei, own, driven, rows)
            road.core_state = state
        if read_own:
            for row in state.own:
                self._row(entities[row], state.ef[row], state.ei[row])
        return state

    def neighbour_vehicles(self, road, vehicle, lane_index):
        """Road.neighbour_vehicles from the arrays of the last step, or None when the
        road has none (moved by hand since, or ``vehicle`` is not on it)."""
        state = road.core_state
        me = None if state is None else state.rows.get(id(vehicle))
        lane = self.table.index.get(lane_index)
        if me is None or lane is None:
            return None
        t = self.table
        front, rear = k.neighbours(state.ef, state.ei, t.lf, t.li, t.search, t.offsets, me, lane)
        found = [row for row in (front, rear) if row >= 0]
        if state.stale and found:
            self._write_back(state, found)  # the caller reads the vehicles it gets
        entities = state.entities
        return (entities[front] if front >= 0 else None, entities[rear] if rear >= 0 else None)

    def lead_and_offset(self, road, vehicle) -> tuple[float, float, float] | None:
        """:func:`rampbench.scenarios.truth.lead_and_offset` from the arrays of the last
        step, or None when the road has none (or ``vehicle`` is not on it)."""
        state = road.core_state
        me = None if state is None else state.rows.get(id(vehicle))
        target = self.table.index.get(vehicle.target_lane_index)
        if me is None or target is None or state.ei[me, k.LANE] < 0:
            return None
        t = self.table
        return k.lead_and_offset(state.ef, state.ei, t.lf, t.li, t.search, t.offsets, me, target)

    def truth(self, road, skip, lane_ids: dict) -> tuple[np.ndarray, ...] | None:
        """(vids, states [x, y, vx, vy, ax, ay, lane id], target lane ids) of every vehicle
        on the road but ``skip``, from the arrays of the last step; None without them.
        ``lane_ids`` maps lane indices to the scenario's lane ids (-1: none)."""
        state = road.core_state
        if state is None:
            return None
        if state.truth_rows is None:
            rows = [r for r in range(state.n_vehicles) if state.entities[r] is not skip]
            state.truth_rows = np.asarray(rows, dtype=np.int64)
            state.vids = np.asarray([state.entities[r].vid for r in rows], dtype=int)
        if self._lane_ids is None:
            self._lane_ids = np.asarray([lane_ids.get(key, -1) for key in self.table.keys])
        rows = state.truth_rows
        heading = state.ef[rows][:, k.HEADING]  # (numpy's cos / sin of this strided view)
        states, target = k.truth_states(
            state.ef, state.ei, rows, self._lane_ids, np.cos(heading), np.sin(heading)
        )
        return state.vids, states, target

    # -- Road.act / Road.step -----------------------------------------------------------
    def act(self, road) -> None:
        state = self._state(road)
        entities, ef, ei, n_vehicles = state.entities, state.ef, state.ei, state.n_vehicles
        t = self.table
        ei[:, k.NEXT_TARGET] = k.NO_TARGET
        # follow_road: the next lane where a target lane ends (RoadNetwork.next_lane)
        for ending in np.flatnonzero(k.after_end(ef, ei, t.lf, t.li, n_vehicles)).tolist():
            position = ef[ending, [k.X, k.Y]]  # (the object may not be written back yet)
            nxt = road.network.next_lane(
                t.keys[ei[ending, k.TARGET_LANE]], route=entities[ending].route,
                position=position, np_random=road.np_random,
            )  # fmt: skip
            ei[ending, k.NEXT_TARGET] = t.index[nxt]
        lo = 0
        for i in [*state.own, n_vehicles]:
            if lo < i:
                k.act(ef, ei, t.lf, t.li, CONSTANTS, t.search, t.offsets, n_vehicles, lo, i)
            if i < n_vehicles:  # a vehicle with its own act, in its place in the order
                v = entities[i]
                v.act()
                self._acted(v, ef[i], ei[i])
            lo = i + 1
        # the decisions reach the objects with the step (Road.act is always followed by
        # Road.step), so they are written back once
        state.acted = True

    def step(self, road, dt: float) -> None:
        # right after act the own rows are those act read or wrote (Road.act is followed
        # by Road.step, nothing in between), so they are not read again
        last = road.core_state
        state = self._state(road, read_own=last is None or not last.acted)
        state.acted = False
        entities, ef, ei, n_vehicles = state.entities, state.ef, state.ei, state.n_vehicles
        for row in state.own:
            if ei[row, k.KIND] == k.PYTHON:
                entities[row].step(dt)
                self._row(entities[row], ef[row], ei[row])
        t = self.table
        k.step(ef, ei, t.lf, t.li, CONSTANTS, n_vehicles, dt)
        collide(ef, ei, n_vehicles, dt)
        # the vehicles with their own act (their rows are read from them again) and the
        # objects now; the driven ones when read (FastRoad.vehicles)
        self._write_back(state, state.own)
        crashed = ei[n_vehicles:, k.CRASHED].tolist()
        for obj, hit in zip(entities[n_vehicles:], crashed, strict=True):
            obj.crashed = bool(hit)  # objects only ever get crashed
        state.stale = True

    def write_back_driven(self, state: _RoadState) -> None:
        """Write the vehicles the kernels drive back into their objects."""
        self._write_back(state, state.driven)
        state.stale = False

    # The columns the write-back reads, taken out of many rows in one fancy index per
    # array (a row-by-row ``tolist`` of all of them cost most of the write-back), out of a
    # few (the ego's, a neighbour query's) row by row (a fancy index costs more there).
    _FLOATS = [
        k.X, k.Y, k.HEADING, k.SPEED, k.STEER, k.ACC, k.TIMER, k.IMPACT_X, k.IMPACT_Y,
        k.WATCH_T,
    ]  # fmt: skip
    _INTS = [k.CRASHED, k.HAS_IMPACT, k.KIND, k.LANE, k.TARGET_LANE, k.WATCH]
    _ROW_FLOATS = itemgetter(*_FLOATS)
    _ROW_INTS = itemgetter(*_INTS)
    _FEW_ROWS = 4

    def _write_back(self, state: _RoadState, rows) -> None:
        """What ``Road.step`` changed in vehicle ``rows``, from the arrays into the objects."""
        entities = state.entities
        keys, lanes = self.table.keys, self.table.lanes
        python, kinematic = k.PYTHON, k.KINEMATIC
        if len(rows) > self._FEW_ROWS:
            floats = state.ef[rows][:, self._FLOATS].tolist()
            ints = state.ei[rows][:, self._INTS].tolist()
        else:
            floats = [self._ROW_FLOATS(state.ef[row].tolist()) for row in rows]
            ints = [self._ROW_INTS(state.ei[row].tolist()) for row in rows]
        vehicles = [entities[row] for row in rows]
        for v, row_floats, row_ints in zip(vehicles, floats, ints, strict=True):
            x, y, heading, speed, steer, acc, timer, ix, iy, watch_t = row_floats
            crashed, has_impact, kind, lane, target, watch = row_ints
            v.crashed = bool(crashed)
            v.impact = np.array([ix, iy]) if has_impact else None
            if kind == python:
                continue
            position = v.position
            position[0], position[1] = x, y
            v.heading = heading
            v.speed = speed
            v.lane_index, v.lane = keys[lane], lanes[lane]
            if kind == kinematic:  # its own act made the action; the step clipped it
                v.action["steering"] = steer
                v.action["acceleration"] = acc
                continue
            v.timer = timer
            v.watch_t, v.watch_vid = watch_t, watch
            v.action = {"steering": steer, "acceleration": acc}
            v.target_lane_index = keys[target]


@dataclass
class _RoadState:
    """One road's entities and their arrays between steps."""

    entities: list
    ids: tuple[int, ...]  # id() of each entity, to tell a changed road in one comparison
    n_vehicles: int
    ef: np.ndarray
    ei: np.ndarray
    own: list[int]  # rows of vehicles with their own act / step
    driven: np.ndarray  # the other vehicle rows: the kernels' act and step
    rows: dict[int, int]  # id(object) -> row
    stale: bool = False  # driven vehicles' objects behind the arrays (FastRoad.sync)
    acted: bool = False  # act ran since the last step: the own rows are current
    truth_rows: np.ndarray | None = None  # the rows and vehicle ids of CompiledTraffic.truth
    vids: np.ndarray | None = None

    def __deepcopy__(self, memo) -> None:
        # a copied road gathers its own arrays (these are keyed on the originals' ids)
        return None
