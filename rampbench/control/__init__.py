"""Shared low-level control: waypoint planner and PID tracking."""

from rampbench.control.pid import PID
from rampbench.control.planner import Command, WaypointPlanner, decode, encode
from rampbench.control.vehicle import PIDVehicle

__all__ = ["PID", "Command", "PIDVehicle", "WaypointPlanner", "decode", "encode"]
