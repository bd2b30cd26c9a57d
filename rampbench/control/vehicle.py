"""The ego vehicle: a highway-env vehicle whose steering and throttle come from PID loops
tracking a waypoint and a target speed at the simulation rate."""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.vehicle.controller import ControlledVehicle

from rampbench.control.pid import PID


def default_config() -> dict:
    """PID gains. Lateral: heading error to the waypoint -> heading-rate command [1/s];
    longitudinal: speed error -> acceleration [m/s^2]."""
    return {
        "lateral": {"kp": 4.0, "ki": 0.0, "kd": 0.2},
        "longitudinal": {"kp": 2.5, "ki": 0.15, "kd": 0.0, "integral_limit": 3.0},
        "max_acceleration": 3.0,
        "max_deceleration": 6.0,
    }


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

    def act(self, action=None) -> None:
        if self.crashed:
            return
        self.follow_road()
        dx, dy = self.waypoint() - self.position
        heading_error = utils.wrap_to_pi(np.arctan2(dy, dx) - self.heading)
        heading_rate = self.lateral_pid(float(heading_error), self.dt)
        # Heading rate -> steering through the kinematic bicycle model (as highway-env).
        # (min / max: np.clip's value on scalars at a fraction of its cost)
        slip = np.arcsin(
            min(max(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate, -1), 1)
        )
        limit = self.MAX_STEERING_ANGLE
        steering = float(min(max(np.arctan(2 * np.tan(slip)), -limit), limit))
        acceleration = self.speed_pid(self.target_speed - self.speed, self.dt)
        acceleration = max(
            min(acceleration, self.acceleration_ceiling), -self.config["max_deceleration"]
        )
        # Never reverse: brake at most to a standstill within one step.
        acceleration = max(acceleration, -self.speed / self.dt)
        self.action = {"steering": steering, "acceleration": float(acceleration)}
