"""The driving-safety field of the paper, eqs. 1-4, vectorized over sources and points.

    E   = E_l + E_s + E_k                                                   (1)
    E_l = M_l R_l (D/2 - |d_l|)^k_l          per lane marking               (2)
    E_s = M_s R_s (1/|d_s|)^k_s              per static obstacle            (3)
    E_k = M_k R_k (1/|d_k|)^k_k1 exp(k_k2 |v_k| cos θ_k)   per moving vehicle (4)

The paper gives the forms, not the constants: every constant here is ours (defaults in
:func:`default_config`). ``d_l`` is the lateral distance from the point to the marking,
and ``D/2 - |d_l|`` is clipped at 0 so the lane field lives only within half a lane of
a marking (largest on it, zero at the lane centre); solid markings weigh more than
dashed ones. ``M_s`` and ``M_k`` are footprint areas [m²]. ``θ_k`` is the angle between
the vehicle's velocity and the direction from the vehicle to the point, so the field
reaches further ahead of a moving vehicle than behind it. Distances are clipped at
``min_distance`` so nothing divides by zero. All coordinates are ego-relative
(x along the road, y toward higher lane ids), as in the observation.
"""

from __future__ import annotations

import numpy as np

from rampbench.control.planner import default_config as planner_defaults
from rampbench.scenarios.ramp_env import EGO_FEATURES

EGO = {name: i for i, name in enumerate(EGO_FEATURES)}
LANE_WIDTH = 4.0
FIELD_FEATURES = (
    "E_ego", "E_l_ego", "E_s_ego", "E_k_ego",
    "E_keep_danger", "E_keep_moderate", "E_keep_safe",
    "E_change_danger", "E_change_moderate", "E_change_safe",
)  # fmt: skip


def default_config() -> dict:
    """Constants of eqs. 2-4 (ours)."""
    return {
        "lane_width": LANE_WIDTH,  # D
        "M_solid": 1.0,  # M_l of a solid marking
        "M_dashed": 0.25,  # M_l of a dashed marking
        "R": 1.0,  # road condition factor R_l = R_s = R_k (dry road)
        "k_l": 2.0,
        "k_s": 1.0,
        "k_k1": 1.0,
        "k_k2": 0.05,  # [s/m]: exp(0.05 * 25 m/s) = 3.5 ahead of a car at 25 m/s
        "vehicle_area": 10.0,  # M_k = 5 m x 2 m
        "min_distance": 1.0,  # [m]
    }


def lane_field(y: np.ndarray, markings: np.ndarray, solid: np.ndarray, c: dict) -> np.ndarray:
    """E_l at lateral positions ``y`` (P,) from markings at ``markings`` (L,), eq. 2."""
    d = np.abs(y[:, None] - markings[None, :])
    m = np.where(solid, c["M_solid"], c["M_dashed"])[None, :]
    return (m * c["R"] * np.clip(c["lane_width"] / 2 - d, 0.0, None) ** c["k_l"]).sum(axis=1)


def static_field(points: np.ndarray, statics: np.ndarray, mask: np.ndarray, c: dict) -> np.ndarray:
    """E_s at ``points`` (P, 2) from static objects ``statics`` (S, 3: x, y, size), eq. 3.

    ``size`` is the object's length; its footprint ``M_s`` is length x 2 m."""
    if len(statics) == 0:
        return np.zeros(len(points))
    d = np.linalg.norm(points[:, None, :] - statics[None, :, :2], axis=-1)
    d = np.maximum(d, c["min_distance"])
    m = statics[None, :, 2] * 2.0
    return (mask[None, :] * m * c["R"] * (1.0 / d) ** c["k_s"]).sum(axis=1)


def kinematic_field(
    points: np.ndarray, vehicles: np.ndarray, mask: np.ndarray, c: dict
) -> np.ndarray:
    """E_k at ``points`` (P, 2) from vehicles (N, >=4: x, y, vx, vy), eq. 4."""
    if len(vehicles) == 0:
        return np.zeros(len(points))
    rel = points[:, None, :] - vehicles[None, :, :2]  # vehicle -> point
    dist = np.linalg.norm(rel, axis=-1)
    d = np.maximum(dist, c["min_distance"])
    vel = vehicles[None, :, 2:4]
    speed = np.linalg.norm(vel, axis=-1)
    cos_theta = np.where(
        (speed > 1e-6) & (dist > 1e-6),
        (rel * vel).sum(axis=-1) / np.maximum(speed * dist, 1e-9),
        0.0,
    )
    e = c["vehicle_area"] * c["R"] * (1.0 / d) ** c["k_k1"] * np.exp(c["k_k2"] * speed * cos_theta)
    return (mask[None, :] * e).sum(axis=1)


def markings_of(ego: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ego-relative lateral positions and solidity of the ego lane's markings and of the
    next marking on each side (types of those unknown to the ego: taken as dashed)."""
    left, right = float(ego[EGO["left_marking"]]), float(ego[EGO["right_marking"]])
    y = np.array([-left - LANE_WIDTH, -left, right, right + LANE_WIDTH])
    solid = np.array([False, ego[EGO["left_solid"]] > 0.5, ego[EGO["right_solid"]] > 0.5, False])
    return y, solid


def field_at(obs: dict, points: np.ndarray, config: dict | None = None) -> np.ndarray:
    """(E_l, E_s, E_k) at ego-relative ``points`` (P, 2): array (P, 3)."""
    c = config or default_config()
    ego = obs["ego"]
    y_m, solid = markings_of(ego)
    e_l = lane_field(points[:, 1], y_m, solid, c)
    e_s = static_field(points, obs["statics"], obs["statics_mask"], c)
    e_k = kinematic_field(points, obs["vehicles"], obs["mask"], c)
    return np.stack([e_l, e_s, e_k], axis=1)


def candidate_targets(obs: dict, planner: dict | None = None) -> np.ndarray:
    """Ego-relative points of the 3 lane-keep and the 3 lane-change waypoints (6, 2)."""
    p = planner or planner_defaults()
    ego = obs["ego"]
    v = max(float(ego[EGO["speed"]]), 0.0)
    lat = float(ego[EGO["lane_offset"]])
    y_change = float(ego[EGO["goal_direction"]]) * LANE_WIDTH - lat
    points = []
    for kind, y in (("keep", -lat), ("change", y_change)):
        for level in ("danger", "moderate", "safe"):
            ahead = max(p["min_lookahead_m"], p[kind][level]["lookahead_s"] * v)
            points.append((ahead, y))
    return np.array(points, dtype=float)


def field_features(obs: dict, config: dict | None = None) -> np.ndarray:
    """The agent's field features: log(1 + ·) of E and its parts at the ego, and of E at
    each candidate waypoint — (10,), ordered as FIELD_FEATURES."""
    points = np.vstack([np.zeros((1, 2)), candidate_targets(obs)])
    parts = field_at(obs, points, config)
    total = parts.sum(axis=1)
    return np.log1p(np.concatenate([[total[0]], parts[0], total[1:]])).astype(np.float32)


def field_grid(obs: dict, xs: np.ndarray, ys: np.ndarray, config: dict | None = None) -> np.ndarray:
    """E on a grid of ego-relative points (len(ys), len(xs)): the paper's Fig. 2."""
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    return field_at(obs, points, config).sum(axis=1).reshape(len(ys), len(xs))
