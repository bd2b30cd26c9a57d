"""What a ramp environment shows a method: the sensed neighbours (Kalman-filtered V2V
tracks), the ego's own state and road context, the nearest static objects and the
feasible actions; and the spaces they live in."""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from highway_env.road.lane import LineType
from highway_env.vehicle.objects import Obstacle

from rampbench.control.planner import N_ACTIONS
from rampbench.sensing import N_STATE
from rampbench.traffic.flow import StationaryVehicle


class Scene(Protocol):
    """What :func:`observe` reads of an environment (a :class:`RampEnv`), named here so
    that this module does not import the environment that imports it."""

    vehicle: Any
    road: Any
    layout: Any
    sensor: Any
    time: float
    config: dict

    def speed_limit(self) -> float: ...
    def lane_change_target(self) -> Any: ...
    def action_mask(self) -> np.ndarray: ...


EGO_FEATURES = (
    "x", "y", "vx", "vy", "ax", "ay", "lane_id", "speed", "heading", "lane_offset",
    "target_lane_id", "to_zone_start", "to_zone_end", "lanes_to_goal", "time_left",
    "speed_limit", "can_change", "goal_direction", "to_dead_end", "left_marking", "left_solid",
    "right_marking", "right_solid",
)  # fmt: skip
N_STATICS = 2
FAR = 500.0  # stand-in distance for "nothing there" [m]


def observation_space(n_neighbours: int) -> gym.spaces.Dict:
    box = gym.spaces.Box
    n = n_neighbours
    return gym.spaces.Dict(
        {
            "vehicles": box(-np.inf, np.inf, (n, N_STATE), np.float32),
            "mask": box(0.0, 1.0, (n,), np.float32),
            "intentions": box(-1.0, 1.0, (n,), np.float32),
            "ego": box(-np.inf, np.inf, (len(EGO_FEATURES),), np.float32),
            "statics": box(-np.inf, np.inf, (N_STATICS, 3), np.float32),
            "statics_mask": box(0.0, 1.0, (N_STATICS,), np.float32),
            # feasible hierarchical actions (1 = allowed), as info["action_mask"]
            "action_mask": box(0.0, 1.0, (N_ACTIONS,), np.float32),
        }
    )


def action_space(action_mode: str, main_speed_limit: float) -> gym.spaces.Space:
    if action_mode == "hierarchical":
        return gym.spaces.Discrete(N_ACTIONS)
    if action_mode == "command":
        # [lane change (> 0.5 = yes), lookahead [m], target speed [m/s]]
        return gym.spaces.Box(
            np.array([0.0, 5.0, 0.0], np.float32),
            np.array([1.0, 100.0, main_speed_limit], np.float32),
        )
    raise ValueError(f"unknown action_mode {action_mode!r}")


def observe(env: Scene) -> dict[str, np.ndarray]:
    """The observation now (the sensor's view of the traffic at ``env.time``)."""
    ego, lay = env.vehicle, env.layout
    lane_ids = lay.lane_ids
    c, s = np.cos(ego.heading), np.sin(ego.heading)
    a = float(ego.action.get("acceleration", 0.0))
    lane_id = lane_ids[ego.lane_index]
    ego_state = np.array(
        [ego.position[0], ego.position[1], ego.speed * c, ego.speed * s, a * c, a * s, lane_id]
    )
    vehicles, mask, intents, _ = env.sensor.observe(env.time, ego_state)
    lane = ego.lane
    s_lane, lat = lane.local_coordinates(ego.position)
    half = lane.width_at(s_lane) / 2
    lines = lane.line_types
    x = float(ego.position[0])
    dead_end = lay.dead_ends.get(lane_id)
    lanes_to_goal = (
        0.0
        if lane_id in lay.goal_lanes
        else abs((max(lay.goal_lanes) if lay.goal_direction < 0 else min(lay.goal_lanes)) - lane_id)
    )
    ego_vec = np.array(
        [
            x,
            ego.position[1],
            ego_state[2],
            ego_state[3],
            ego_state[4],
            ego_state[5],
            lane_id,
            ego.speed,
            ego.heading,
            lat,
            lane_ids[ego.target_lane_index],
            lay.zone[0] - x,
            lay.zone[1] - x,
            lanes_to_goal,
            env.config["duration"] - env.time,
            env.speed_limit(),
            float(env.lane_change_target() is not None),
            float(lay.goal_direction),
            (dead_end - x) if dead_end is not None else FAR,
            half + lat,
            float(lines[0] == LineType.CONTINUOUS_LINE),
            half - lat,
            float(lines[1] == LineType.CONTINUOUS_LINE),
        ],  # fmt: skip
        dtype=np.float32,
    )
    statics = np.zeros((N_STATICS, 3), np.float32)
    statics_mask = np.zeros(N_STATICS, np.float32)
    fixed = [o for o in env.road.objects if isinstance(o, Obstacle)] + [
        v for v in env.road.vehicles if isinstance(v, StationaryVehicle)
    ]
    fixed.sort(key=lambda o: float(np.hypot(*(o.position - ego.position))))
    for i, o in enumerate(fixed[:N_STATICS]):
        statics[i] = (o.position[0] - x, o.position[1] - ego.position[1], o.LENGTH)
        statics_mask[i] = 1.0
    return {
        "vehicles": vehicles,
        "mask": mask,
        "intentions": np.clip(intents, -1.0, 1.0).astype(np.float32),
        "ego": ego_vec,
        "statics": statics,
        "statics_mask": statics_mask,
        "action_mask": env.action_mask().astype(np.float32),
    }
