"""From an environment observation to the flat per-step feature vector the encoders read.

One decision step becomes ``[nodes (M x NODE_DIM), node mask (M), field (10), ego]``
with M = 1 + N (the ego is node 0), numbers scaled to about unit range.
"""

from __future__ import annotations

import numpy as np

from rampbench.features.safety_field import FIELD_FEATURES, field_features
from rampbench.scenarios.ramp_env import EGO_FEATURES

EGO = {name: i for i, name in enumerate(EGO_FEATURES)}
NODE_DIM = 8  # px, py, vx, vy, ax, ay, lane relative to the ego, intention
FIELD_DIM = len(FIELD_FEATURES)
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


def featurize(obs: dict, with_field: bool = True) -> np.ndarray:
    """The flat feature vector of one observation (float32)."""
    veh, mask, intent, ego = obs["vehicles"], obs["mask"], obs["intentions"], obs["ego"]
    n = len(mask)
    nodes = np.zeros((n + 1, NODE_DIM), np.float32)
    lane = ego[EGO["lane_id"]]
    nodes[0, 2:6] = ego[[EGO["vx"], EGO["vy"], EGO["ax"], EGO["ay"]]] / [30.0, 30.0, 5.0, 5.0]
    nodes[1:, 0] = veh[:, 0] / 50.0
    nodes[1:, 1] = veh[:, 1] / 8.0
    nodes[1:, 2:4] = veh[:, 2:4] / 30.0
    nodes[1:, 4:6] = veh[:, 4:6] / 5.0
    nodes[1:, 6] = veh[:, 6] - lane
    nodes[1:, 7] = intent
    nodes[1:] *= mask[:, None]
    node_mask = np.concatenate([[1.0], mask]).astype(np.float32)
    field = field_features(obs) if with_field else np.zeros(FIELD_DIM, np.float32)
    ego_vec = np.array([ego[EGO[k]] / _SCALE.get(k, 1.0) for k in EGO_KEYS], dtype=np.float32)
    ego_vec[EGO_KEYS.index("target_lane_id")] = ego[EGO["target_lane_id"]] - lane
    ego_vec = np.clip(ego_vec, -5.0, 5.0)
    return np.concatenate([nodes.ravel(), node_mask, field, ego_vec]).astype(np.float32)
