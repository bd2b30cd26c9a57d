"""IDM/MOBIL traffic at a physical density, kept in a window around the ego.

Density is vehicles per km per lane. Gaps are ``min_gap`` plus an exponential part, so
their mean is 1000/density m. Vehicles are spawned in ``[ego_x - behind, ego_x + ahead]``
at reset; afterwards vehicles that fall out of the window are removed and new ones enter
at its upstream edge, so the density the ego meets stays what was asked for.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from highway_env import utils
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

from rampbench.road.geometry import Layout
from rampbench.traffic import drivers
from rampbench.traffic.compiled import CompiledTraffic
from rampbench.traffic.kernels import ENTERING_SPEED, IDM, MERGING

DENSITIES = {"low": 10.0, "medium": 20.0, "high": 30.0, "congested": 45.0}


class StationaryVehicle(Vehicle):
    """A parked vehicle (the paper's construction vehicle): never moves."""

    def act(self, action=None) -> None:
        self.action = {"steering": 0.0, "acceleration": 0.0}

    def step(self, dt: float) -> None:
        pass


def _clip(x, lo, hi):
    """``np.clip`` of one scalar: the same value, without numpy's per-call dispatch
    (np.clip on scalars was the largest single cost of an IDM step)."""
    return lo if x < lo else hi if x > hi else x


# 4: the non-yielding-heavy condition is a scene (a dense stream of drivers who never
# yield or yield at once), so the mixture changed; 3: heterogeneous drivers who may not
# yield (traffic.drivers); 2: traffic never reverses; 1: highway-env's kinematics let
# IDM's braking drive a stopped car below 0 m/s (MIN_SPEED is -40), so a ramp merger
# stalled at the lane end backed into whoever waited behind it
TRAFFIC_VERSION = 4


class ForwardIDMVehicle(IDMVehicle):
    """highway-env's IDM/MOBIL vehicle that stops instead of reversing: its speed is held
    at >= 0 after each step. IDM brakes a car standing behind a wall (a lane end, a
    stopped leader) further, and highway-env's ``Vehicle.step`` integrates that into a
    negative speed; real drivers stand still. Every traffic path applies it (the stock
    objects, the object fast path and the compiled core)."""

    def step(self, dt: float) -> None:
        super().step(dt)
        if self.speed < 0.0:  # type: ignore[has-type]
            self.speed = 0.0


class FastIDMVehicle(ForwardIDMVehicle):
    """highway-env's IDM/MOBIL vehicle with its scalar ``np.clip`` calls replaced by
    :func:`_clip`; every other operation is the stock one, in the same order, so the
    trajectories are bit for bit those of ``IDMVehicle`` (numpy's transcendental
    functions are kept: ``math``'s differ from them in the last bits)."""

    def act(self, action=None) -> None:
        if self.crashed:
            return
        action = {}
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        action["steering"] = _clip(
            self.steering_control(self.target_lane_index),
            -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE,
        )  # fmt: skip
        action["acceleration"] = self.acceleration(
            ego_vehicle=self, front_vehicle=self.leader(self.lane_index)
        )
        if self.lane_index != self.target_lane_index:
            front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.target_lane_index)
            target_idm_acceleration = self.acceleration(
                ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle
            )
            action["acceleration"] = min(action["acceleration"], target_idm_acceleration)
        action["acceleration"] = _clip(action["acceleration"], -self.ACC_MAX, self.ACC_MAX)
        Vehicle.act(self, action)

    def leader(self, lane_index):
        """The vehicle this driver follows in its own lane: highway-env's nearest one
        ahead (its IDM ignores the rear vehicle the stock ``act`` also passes)."""
        return self.road.neighbour_vehicles(self, lane_index)[0]

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
            return 0
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
            ego_target_speed = _clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (
            1
            - np.power(
                max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)), self.DELTA
            )
        )
        if front_vehicle:
            d = ego_vehicle.lane_distance_to(front_vehicle)
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(ego_vehicle, front_vehicle) / utils.not_zero(d), 2
            )
        return acceleration

    def steering_control(self, target_lane_index) -> float:
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)
        lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
        heading_command = np.arcsin(
            _clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1)
        )
        heading_ref = lane_future_heading + _clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(
            _clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1)
        )
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        steering_angle = _clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)
        return float(steering_angle)


class MergingVehicle(ForwardIDMVehicle):
    """Ramp traffic: on the acceleration lane the lane change onto the main road is
    mandatory (no acceleration-gain test, allowed at any speed, a firmer braking limit
    for the new follower), so ramp vehicles do not stall at the lane end the way stock
    IDM/MOBIL does in dense traffic (highway-env issue #259)."""

    LANE_CHANGE_MAX_BRAKING_IMPOSED = 4.0
    LANE_CHANGE_DELAY = 0.5

    def change_lane_policy(self) -> None:
        network = self.road.network
        lane = network.get_lane(self.lane_index)
        if self.lane_index != self.target_lane_index or not lane.forbidden:  # type: ignore[has-type]
            return super().change_lane_policy()
        for side in network.side_lanes(self.lane_index):
            new_front, new_rear = self.road.neighbour_vehicles(self, side)
            braking = self.acceleration(ego_vehicle=new_rear, front_vehicle=self)
            own = self.acceleration(ego_vehicle=self, front_vehicle=new_front)
            limit = -self.LANE_CHANGE_MAX_BRAKING_IMPOSED
            if braking >= limit and own >= limit:
                self.target_lane_index = side
                return None
        return None


class FastMergingVehicle(MergingVehicle, FastIDMVehicle):
    """:class:`MergingVehicle` on :class:`FastIDMVehicle`'s arithmetic."""


class DriverVehicle(FastIDMVehicle):
    """A main-road driver of :mod:`rampbench.traffic.drivers`: its own IDM parameters and
    politeness (instance attributes over highway-env's class constants, which its
    arithmetic reads), and a cooperation level toward vehicles entering its lane, used
    for its own lane's leader (:meth:`leader`, which :class:`FastIDMVehicle`'s ``act``
    asks). The object-path reference of the compiled core's ``cooperative_leader``,
    operation for operation."""

    def __init__(self, *args, driver: drivers.Driver, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.set_driver(driver)
        self.watch_vid = -1  # the entering vehicle it watches
        self.watch_t = 0.0  # ... for this long

    def set_driver(self, driver: drivers.Driver) -> None:
        """Give the vehicle ``driver``'s parameters (the compiled core reads them again)."""
        self.driver = driver
        self.COMFORT_ACC_MAX = driver.max_acceleration
        self.COMFORT_ACC_MIN = -driver.comfortable_deceleration
        self.TIME_WANTED = driver.time_headway_s
        self.DISTANCE_WANTED = driver.distance_wanted_m
        self.POLITENESS = driver.politeness
        self.__dict__.pop("_core_static", None)  # the compiled core's cached columns

    def step(self, dt: float) -> None:
        self.watch_t += dt
        super().step(dt)

    def leader(self, lane_index):
        """The nearest vehicle (or object) ahead in the lane, or the nearest one entering
        it (beside it or within its edge's metre, not in it, moving toward its centre) if
        nearer and the driver, having watched it for its reaction time, yields."""
        road = self.road
        lane = road.network.get_lane(lane_index)
        s = lane.local_coordinates(self.position)[0]
        search = road._search_lanes(lane_index)
        front = entering = None
        s_front = s_entering = on_entering = lat_entering = 0.0
        lane_entering = None
        for v in road.vehicles + road.objects:
            if v is self or isinstance(v, Landmark):
                continue
            found = near = False
            inside = not isinstance(v, Vehicle)
            for search_lane, offset in search:
                s_v, lat_v = search_lane.local_coordinates(v.position)
                if not search_lane.on_lane(v.position, s_v, lat_v, margin=search_lane.width):
                    continue
                if not near:
                    near = True
                    s_near, on_near, lat_near, lane_near = s_v + offset, s_v, lat_v, search_lane
                if not search_lane.on_lane(v.position, s_v, lat_v, margin=1):
                    continue
                if not found:
                    found, s_found = True, s_v + offset
                if isinstance(v, Vehicle) and v.lane is search_lane:
                    inside = True
            if inside:
                if found and s_found >= s and (front is None or s_found < s_front):
                    front, s_front = v, s_found
            elif (
                near
                and isinstance(v, Vehicle)
                and s_near >= s
                and (entering is None or s_near < s_entering)
                and self.entering_speed(v, lane_near, on_near, lat_near)[0] >= ENTERING_SPEED
            ):
                entering, s_entering = v, s_near
                on_entering, lat_entering, lane_entering = on_near, lat_near, lane_near
        watched = entering.vid if entering is not None else -1
        if watched != self.watch_vid:
            self.watch_vid, self.watch_t = watched, 0.0
        if (
            entering is not None
            and (front is None or s_entering < s_front)
            and self.watch_t >= self.driver.reaction_s
            and self.yields(entering, s, s_entering, on_entering, lat_entering, lane_entering)
        ):
            return entering
        return front

    @staticmethod
    def entering_speed(other, lane, s_on, lat) -> tuple[float, float]:
        """(speed toward ``lane``'s centre, heading relative to it) of ``other``."""
        relative = other.heading - lane.heading_at(s_on)
        lateral = other.speed * np.sin(relative)
        return (-lateral if lat > 0.0 else lateral), relative

    def yields(self, other, s_me, s_other, s_on, lat, lane) -> bool:
        """Bouton et al.'s rule (see :mod:`rampbench.traffic.drivers`)."""
        c = self.driver.cooperation
        if not c > 0.0:
            return False
        toward, relative = self.entering_speed(other, lane, s_on, lat)
        t_in = max(abs(lat) - lane.width / 2, 0.0) / toward
        lead = s_other + other.speed * np.cos(relative) * t_in - (s_me + self.speed * t_in)
        return bool(lead > 0.0 and lead >= (1.0 - c) * self.desired_gap(self, other))


TRAFFIC_CORES = ("compiled", "objects")


def compiled_traffic(network) -> CompiledTraffic:
    """The compiled core for a road network (one per network: forks share it)."""
    core = getattr(network, "_compiled_traffic", None)
    if core is None:
        core = CompiledTraffic(
            network, {FastIDMVehicle: IDM, FastMergingVehicle: MERGING, DriverVehicle: IDM}
        )
        network._compiled_traffic = core
    return core


class Traffic:
    """Spawns, removes and numbers the non-ego vehicles of one episode."""

    def __init__(
        self,
        road,
        layout: Layout,
        rng: np.random.Generator,
        config: dict,
        driver_rng: np.random.Generator | None = None,
    ) -> None:
        fast = bool(config.get("fast", True))
        self.idm_class: type[IDMVehicle] = FastIDMVehicle if fast else ForwardIDMVehicle
        self.merging_class: type[IDMVehicle] = FastMergingVehicle if fast else MergingVehicle
        core = config.get("traffic_core", "compiled")
        if core not in TRAFFIC_CORES:
            raise ValueError(f"traffic_core: one of {TRAFFIC_CORES}, not {core!r}")
        if fast and core == "compiled":
            road.core = compiled_traffic(road.network)
        self.road = road
        self.layout = layout
        self.rng = rng
        density = config["density"]
        if isinstance(density, str) and density not in DENSITIES:
            raise ValueError(
                f"density: one of {', '.join(DENSITIES)} or veh/km/lane, not {density!r}"
            )
        self.density = float(DENSITIES[density] if isinstance(density, str) else density)
        if not self.density > 0.0:
            raise ValueError(
                f"density: a positive number of vehicles per km per lane, not {density!r}"
            )
        self.mean_gap = 1000.0 / self.density
        self.min_gap = float(config["traffic"]["min_gap"])
        self.speed_range = tuple(config["traffic"]["desired_speed_fraction"])
        self.behind = float(config["traffic"]["window_behind"])
        self.ahead = float(config["traffic"]["window_ahead"])
        self.limit = float(config["main_speed_limit"])
        # the main-road drivers' mix (None: highway-env's one driver), drawn from a
        # stream of its own, so that two mixes share every spawn position and speed
        self.mix = drivers.resolve(config["traffic"].get("drivers", drivers.default_config()))
        self.driver_rng = driver_rng if driver_rng is not None else np.random.default_rng(0)
        self.next_id = 1
        self.ego: Vehicle | None = None  # never removed from the window
        self._pending_gap: dict[int, float] = {}

    def _gap(self) -> float:
        return self.min_gap + self.rng.exponential(self.mean_gap - self.min_gap)

    def _add(self, vehicle: Vehicle) -> Vehicle:
        vehicle.vid = self.next_id
        self.next_id += 1
        self.road.vehicles.append(vehicle)
        return vehicle

    def spawn_idm(
        self,
        lane_index,
        s: float,
        desired: float,
        speed: float,
        cls: type | None = None,
        driver: dict | None = None,
    ) -> IDMVehicle:
        """A traffic vehicle: a driver of the mix (``driver`` overrides some of its
        parameters) unless the mix is highway-env's one driver or ``cls`` is given."""
        lane = self.road.network.get_lane(lane_index)
        position, heading = lane.position(s, 0.0), lane.heading_at(s)
        if cls is None and self.mix is not None:
            drawn = drivers.draw(self.mix, self.driver_rng, DriverVehicle.LENGTH)
            drawn = dataclasses.replace(drawn, **(driver or {}))
            v = DriverVehicle(
                self.road, position, heading, speed, target_speed=desired, driver=drawn
            )
        else:
            cls = self.idm_class if cls is None else cls
            v = cls(self.road, position, heading, speed, target_speed=desired)
        v.target_lane_index = lane_index
        v.randomize_behavior()
        return self._add(v)

    def _desired(self) -> float:
        lo, hi = self.speed_range
        return float(self.rng.uniform(lo, hi) * self.limit)

    def populate(self, ego_x: float, ego_lane_id: int | None, keep_clear: float = 25.0) -> None:
        """Fill every main lane of the window around the ego at the target density."""
        lay = self.layout
        x_lo = max(lay.x_start + 5.0, ego_x - self.behind)
        x_hi = min(lay.x_end - 20.0, ego_x + self.ahead)
        for lane_id in range(lay.n_main):
            x = x_lo + self.rng.uniform(0.0, self.mean_gap)
            while x < x_hi:
                if not (lane_id == ego_lane_id and abs(x - ego_x) < keep_clear):
                    where = lay.main_lane_at(lane_id, x)
                    if where is not None:
                        desired = self._desired()
                        self.spawn_idm(where[0], where[1], desired, desired)
                x += self._gap()
            self._pending_gap[lane_id] = self._gap()

    def maintain(self, ego_x: float) -> None:
        """Remove vehicles outside the window; let new ones in at its upstream edge."""
        lay = self.layout
        lo = ego_x - self.behind - 30.0
        hi = min(lay.x_end - 5.0, ego_x + self.ahead + 100.0)
        ego = self.ego
        kept = [
            v
            for v in self.road.vehicles
            if v is ego or isinstance(v, StationaryVehicle) or lo <= v.position[0] <= hi
        ]
        if len(kept) != len(self.road.vehicles):
            self.road.vehicles[:] = kept
        x_edge = max(lay.x_start + 5.0, ego_x - self.behind)
        for lane_id in range(lay.n_main):
            where = lay.main_lane_at(lane_id, x_edge)
            if where is None:
                continue
            lane_index = where[0]
            in_lane = [
                v
                for v in self.road.vehicles
                if v is not ego
                and getattr(v, "lane_index", None) is not None
                and lay.lane_ids.get(v.lane_index) == lane_id
                and v.position[0] >= x_edge - 5.0
            ]
            rear = min(in_lane, key=lambda v: v.position[0], default=None)
            room = (rear.position[0] - x_edge) if rear is not None else np.inf
            if room >= self._pending_gap[lane_id]:
                desired = self._desired()
                speed = desired if rear is None else min(desired, rear.speed)
                self.spawn_idm(lane_index, where[1], desired, speed)
                self._pending_gap[lane_id] = self._gap()
        self.road.vehicles_changed()
