"""The shared waypoint planner: a hierarchical decision -> a waypoint and a target speed.

Upper level ``{lane keep, lane change}`` times lower level ``{danger, moderate, safe}``.
A lane change always means one lane toward the goal (onto the main road in cut-in, one
lane toward the exit in cut-out). The waypoint lies on the centre line of the current
(keep) or target (change) lane, ``lookahead`` metres ahead; the PID loops of
:class:`~rampbench.control.vehicle.PIDVehicle` track it.

The constants are ours (the paper names the classes only): *danger* is far ahead and
fast, for gradual manoeuvres at speed; *safe* is near and slow, for tight gaps or waiting.
"""

from __future__ import annotations

from dataclasses import dataclass

LANE_KEEP, LANE_CHANGE = 0, 1
DANGER, MODERATE, SAFE = 0, 1, 2
UPPER_ACTIONS = ("lane_keep", "lane_change")
LOWER_ACTIONS = ("danger", "moderate", "safe")
N_ACTIONS = len(UPPER_ACTIONS) * len(LOWER_ACTIONS)


def encode(upper: int, lower: int) -> int:
    """Flat discrete action index of an (upper, lower) pair."""
    return upper * len(LOWER_ACTIONS) + lower


def decode(action: int) -> tuple[int, int]:
    """(upper, lower) pair of a flat discrete action index."""
    return divmod(int(action), len(LOWER_ACTIONS))


@dataclass(frozen=True)
class Command:
    """What the PID loops track until the next decision."""

    change_lane: bool
    lookahead_m: float
    target_speed: float


def default_config() -> dict:
    """Planner constants: lookahead as a time headway [s] at the current speed (with a
    floor [m]) and a target speed change [m/s] per class; ``None`` = the speed limit."""
    return {
        "min_lookahead_m": 10.0,
        "keep": {
            "danger": {"lookahead_s": 2.5, "speed_delta": None},
            "moderate": {"lookahead_s": 1.8, "speed_delta": 0.0},
            "safe": {"lookahead_s": 1.2, "speed_delta": -5.0},
        },
        "change": {
            "danger": {"lookahead_s": 2.5, "speed_delta": 3.0},
            "moderate": {"lookahead_s": 1.8, "speed_delta": 0.0},
            "safe": {"lookahead_s": 1.2, "speed_delta": -3.0},
        },
    }


class WaypointPlanner:
    """Maps a flat hierarchical action to a :class:`Command`."""

    def __init__(self, config: dict | None = None) -> None:
        self.config = default_config()
        if config:
            self.config.update(config)

    def command(self, action: int, speed: float, speed_limit: float) -> Command:
        upper, lower = decode(action)
        level = self.config["change" if upper == LANE_CHANGE else "keep"][LOWER_ACTIONS[lower]]
        lookahead = max(self.config["min_lookahead_m"], level["lookahead_s"] * max(speed, 0.0))
        delta = level["speed_delta"]
        target = speed_limit if delta is None else speed + delta
        return Command(
            change_lane=upper == LANE_CHANGE,
            lookahead_m=float(lookahead),
            target_speed=float(min(max(target, 0.0), speed_limit)),
        )
