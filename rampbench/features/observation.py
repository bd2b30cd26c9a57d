"""From an environment observation to the flat per-step feature vector the encoders read.

One decision step becomes ``[nodes (M x NODE_DIM), node mask (M), field, ego]`` with
M = 1 + N (the ego is node 0), numbers scaled to about unit range.

A neighbour's node says what the paper's attention is "based on — position, distance,
and velocity" — relative to the ego: Δx, Δy, distance, relative velocity (its own minus
the ego's, so negative Δvx ahead is closing), acceleration, its lane relative to the
ego's as a one-hot (same lane, the lane toward the goal, the other adjacent lane,
further), the bumper gap along the road, the time to collision (capped at
``TTC_CAP_S``; the cap when not closing) and its V2V lane intention. The ego's own node
carries its velocity and acceleration. Scales are ours.
"""

from __future__ import annotations

import numpy as np

from rampbench.features.safety_field import FIELD_FEATURES, field_features
from rampbench.scenarios.observation import EGO_FEATURES

EGO = {name: i for i, name in enumerate(EGO_FEATURES)}
NODE_FEATURES = (
    "dx", "dy", "distance", "dvx", "dvy", "ax", "ay",
    "lane_same", "lane_target", "lane_other_side", "lane_far", "gap", "ttc", "intention",
)  # fmt: skip
NODE_DIM = len(NODE_FEATURES)
FIELD_DIM = len(FIELD_FEATURES)
TTC_CAP_S = 10.0
VEHICLE_LENGTH = 5.0
EGO_KEYS = (
    "speed", "lane_offset", "heading", "to_zone_start", "to_zone_end", "lanes_to_goal",
    "time_left", "speed_limit", "can_change", "goal_direction", "to_dead_end",
    "target_lane_id",
)  # fmt: skip
EGO_DIM = len(EGO_KEYS)
_SCALE = {"speed": 30.0, "lane_offset": 2.0, "to_zone_start": 100.0, "to_zone_end": 100.0,
          "time_left": 30.0, "speed_limit": 30.0, "to_dead_end": 100.0}  # fmt: skip


def layout(n_neighbours: int) -> dict[str, slice]:
    """Where each part sits in the flat vector."""
    m = n_neighbours + 1
    a = m * NODE_DIM
    return {
        "nodes": slice(0, a),
        "mask": slice(a, a + m),
        "field": slice(a + m, a + m + FIELD_DIM),
        "ego": slice(a + m + FIELD_DIM, a + m + FIELD_DIM + EGO_DIM),
    }


def feature_dim(n_neighbours: int) -> int:
    return layout(n_neighbours)["ego"].stop


def node_features(obs: dict) -> np.ndarray:
    """(1 + N, NODE_DIM): the ego's node, then one per sensed neighbour (zero when masked)."""
    veh, mask, intent, ego = obs["vehicles"], obs["mask"], obs["intentions"], obs["ego"]
    n = len(mask)
    nodes = np.zeros((n + 1, NODE_DIM), np.float32)
    lane = float(ego[EGO["lane_id"]])
    goal = float(ego[EGO["goal_direction"]])
    ego_v = ego[[EGO["vx"], EGO["vy"]]].astype(np.float32)
    nodes[0, 3:5] = ego_v / 30.0
    nodes[0, 5:7] = ego[[EGO["ax"], EGO["ay"]]] / 5.0
    dx, dy = veh[:, 0], veh[:, 1]
    dv = veh[:, 2:4] - ego_v
    rel_lane = np.round(veh[:, 6] - lane)
    gap = np.abs(dx) - VEHICLE_LENGTH
    closing = np.where(dx > 0.0, -dv[:, 0], dv[:, 0])  # > 0: the gap shrinks
    ttc = np.where(closing > 1e-3, np.maximum(gap, 0.0) / np.maximum(closing, 1e-3), TTC_CAP_S)
    nodes[1:, 0] = dx / 50.0
    nodes[1:, 1] = dy / 8.0
    nodes[1:, 2] = np.hypot(dx, dy) / 50.0
    nodes[1:, 3:5] = dv / 10.0
    nodes[1:, 5:7] = veh[:, 4:6] / 5.0
    nodes[1:, 7] = rel_lane == 0
    nodes[1:, 8] = (rel_lane == goal) & (goal != 0)
    nodes[1:, 9] = (rel_lane == -goal) & (goal != 0)
    nodes[1:, 10] = np.abs(rel_lane) > 1
    nodes[1:, 11] = np.clip(gap, -5.0, 100.0) / 20.0
    nodes[1:, 12] = np.minimum(ttc, TTC_CAP_S) / TTC_CAP_S
    nodes[1:, 13] = intent
    nodes[1:] *= mask[:, None]
    return nodes


def featurize(obs: dict, with_field: bool = True) -> np.ndarray:
    """The flat feature vector of one observation (float32)."""
    mask, ego = obs["mask"], obs["ego"]
    lane = ego[EGO["lane_id"]]
    nodes = node_features(obs)
    node_mask = np.concatenate([[1.0], mask]).astype(np.float32)
    field = field_features(obs) if with_field else np.zeros(FIELD_DIM, np.float32)
    ego_vec = np.array([ego[EGO[k]] / _SCALE.get(k, 1.0) for k in EGO_KEYS], dtype=np.float32)
    ego_vec[EGO_KEYS.index("target_lane_id")] = ego[EGO["target_lane_id"]] - lane
    ego_vec = np.clip(ego_vec, -5.0, 5.0)
    return np.concatenate([nodes.ravel(), node_mask, field, ego_vec]).astype(np.float32)
