"""The ego vehicle: a highway-env vehicle whose steering and throttle come from PID loops
tracking a waypoint and a target speed at the simulation rate.

The controller runs every simulation step, so it is one compiled call
(:func:`ego_controls`): the waypoint on the target lane (straight and sine lanes, the
lanes our roads use, computed as highway-env computes them, to the bit; other lanes get
their waypoint from the lane object), the heading error, both PID loops and the limits.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import AbstractLane, SineLane, StraightLane
from highway_env.vehicle.controller import ControlledVehicle
from numba import njit

from rampbench.control.pid import PID, pid_step
from rampbench.numerics import not_zero, wrap_to_pi

# a target lane's row for ego_controls: its kind, its geometry (highway-env's
# StraightLane / SineLane attributes), or, for another lane, the waypoint itself
OTHER, STRAIGHT, SINE = 0, 1, 2
N_LANE_ROW = 11
HALF_VEHICLE_LENGTH = AbstractLane.VEHICLE_LENGTH / 2  # after_end's margin


def default_config() -> dict:
    """PID gains. Lateral: heading error to the waypoint -> heading-rate command [1/s];
    longitudinal: speed error -> acceleration [m/s^2]."""
    return {
        "lateral": {"kp": 4.0, "ki": 0.0, "kd": 0.2},
        "longitudinal": {"kp": 2.5, "ki": 0.15, "kd": 0.0, "integral_limit": 3.0},
        "max_acceleration": 3.0,
        "max_deceleration": 6.0,
    }


def lane_row(lane: AbstractLane) -> np.ndarray | None:
    """The geometry ego_controls reads for a straight or sine lane (None for others)."""
    if not isinstance(lane, StraightLane):
        return None
    row = np.zeros(N_LANE_ROW)
    sine = isinstance(lane, SineLane)
    row[0] = SINE if sine else STRAIGHT
    row[1:3], row[3:5], row[5:7] = lane.start, lane.direction, lane.direction_lateral
    if sine:
        row[7:10] = lane.amplitude, lane.pulsation, lane.phase
    row[10] = lane.length
    return row


@njit(cache=True)
def ego_controls(
    lane, check_end, x, y, heading, speed, target_speed, lookahead, ceiling, limits, lateral,
    longitudinal,
):  # fmt: skip
    """(ended, steering, acceleration) of PIDVehicle.act; ``ended`` (with ``check_end``):
    the target lane ends here, follow_road must pick the next one first (nothing else is
    computed, no loop is stepped).

    ``lane``: the target lane's row (:func:`lane_row`, or kind OTHER with the waypoint
    in columns 1-2); ``limits``: (half length, max steering, max deceleration, dt);
    ``lateral`` / ``longitudinal``: the PID loops' arrays, stepped in place."""
    kind = lane[0]
    if kind == OTHER:
        wx, wy = lane[1], lane[2]
    else:
        # StraightLane / SineLane.local_coordinates, after_end and position(s, 0)
        dx, dy = x - lane[1], y - lane[2]
        s = dx * lane[3] + dy * lane[4]
        if check_end and s > lane[10] - HALF_VEHICLE_LENGTH:
            return True, 0.0, 0.0
        s = s + lookahead
        lat = 0.0
        if kind == SINE:
            lat = lat + lane[7] * np.sin(lane[8] * s + lane[9])
        wx = lane[1] + s * lane[3] + lat * lane[5]
        wy = lane[2] + s * lane[4] + lat * lane[6]
    half_length, max_steering, max_deceleration, dt = limits[0], limits[1], limits[2], limits[3]
    heading_error = wrap_to_pi(np.arctan2(wy - y, wx - x) - heading)
    heading_rate = pid_step(lateral, heading_error, dt)
    # heading rate -> steering through the kinematic bicycle model (as highway-env)
    slip = np.arcsin(min(max(half_length / not_zero(speed) * heading_rate, -1.0), 1.0))
    steering = min(max(np.arctan(2 * np.tan(slip)), -max_steering), max_steering)
    acceleration = pid_step(longitudinal, target_speed - speed, dt)
    acceleration = max(min(acceleration, ceiling), -max_deceleration)
    # never reverse: brake at most to a standstill within one step
    acceleration = max(acceleration, -speed / dt)
    return False, steering, acceleration


class PIDVehicle(ControlledVehicle):
    """Tracks ``target_lane_index`` at ``lookahead`` metres ahead, at ``target_speed``."""

    def __init__(self, road, position, heading: float = 0.0, speed: float = 0.0, **kwargs):
        config = kwargs.pop("config", None) or default_config()
        super().__init__(road, position, heading, speed, **kwargs)
        self.config = config
        self.lookahead = 20.0
        lat, lon = config["lateral"], config["longitudinal"]
        self.lateral_pid = PID(lat["kp"], lat["ki"], lat["kd"])
        self.speed_pid = PID(
            lon["kp"],
            lon["ki"],
            lon["kd"],
            integral_limit=lon.get("integral_limit", float("inf")),
            output_limit=(-config["max_deceleration"], config["max_acceleration"]),
        )
        self.dt = 0.1
        self.headway = 1.5
        # set every simulation step by the scenario from the ego's sensed view
        # (rampbench.control.following): the most acceleration car following allows
        self.acceleration_ceiling = float("inf")
        self._lane_rows: dict = {}  # target lane index -> its lane_row

    def set_command(
        self, target_lane_index, lookahead: float, target_speed: float, headway: float = 1.5
    ) -> None:
        """Set what the loops track until the next decision."""
        self.target_lane_index = target_lane_index
        self.lookahead = float(lookahead)
        self.target_speed = float(target_speed)
        self.headway = float(headway)

    def waypoint(self) -> np.ndarray:
        lane = self.road.network.get_lane(self.target_lane_index)
        s, _ = lane.local_coordinates(self.position)
        return lane.position(s + self.lookahead, 0.0)

    def _target_row(self, follow: bool) -> np.ndarray:
        """The target lane's :func:`lane_row`, or for a lane ego_controls cannot project
        on, its waypoint (after follow_road, with ``follow``, as act orders them)."""
        row = self._lane_rows.get(self.target_lane_index)
        if row is None:
            row = lane_row(self.road.network.get_lane(self.target_lane_index))
            if row is None:
                if follow:
                    self.follow_road()
                row = np.zeros(N_LANE_ROW)
                row[0] = OTHER
                row[1:3] = self.waypoint()
                return row
            self._lane_rows[self.target_lane_index] = row
        return row

    def act(self, action=None) -> None:
        if self.crashed:
            return
        x, y = self.position
        limits = np.array(
            [self.LENGTH / 2, self.MAX_STEERING_ANGLE, self.config["max_deceleration"], self.dt]
        )
        args = (float(x), float(y), float(self.heading), float(self.speed),
                float(self.target_speed), float(self.lookahead),
                float(self.acceleration_ceiling), limits, self.lateral_pid.loop,
                self.speed_pid.loop)  # fmt: skip
        ended, steering, acceleration = ego_controls(self._target_row(True), True, *args)
        if ended:  # ControlledVehicle.follow_road: at the lane's end, on to the next one
            self.follow_road()
            _, steering, acceleration = ego_controls(self._target_row(False), False, *args)
        self.action = {"steering": steering, "acceleration": acceleration}
