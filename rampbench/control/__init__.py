"""Shared low-level control: waypoint planner and PID tracking."""

from rampbench.control.pid import PID
from rampbench.control.planner import Command, WaypointPlanner, decode, encode

__all__ = ["PID", "Command", "WaypointPlanner", "decode", "encode"]
