"""The driving-safety field of the paper, eqs. 1-4, vectorized over sources and points.

    E   = E_l + E_s + E_k                                                   (1)
    E_l = M_l R_l (D/2 - |d_l|)^k_l          per lane marking               (2)
    E_s = M_s R_s (1/|d_s|)^k_s              per static obstacle            (3)
    E_k = M_k R_k (1/|d_k|)^k_k1 exp(k_k2 |v_k| cos θ_k)   per moving vehicle (4)

The paper gives the forms, not the constants: every constant here is ours (defaults in
:func:`default_config`). ``d_l`` is the lateral distance from the point to the marking,
and ``D/2 - |d_l|`` is clipped at 0 so the lane field lives only within half a lane of
a marking (largest on it, zero at the lane centre); solid markings weigh more than
dashed ones. ``M_s`` and ``M_k`` are footprint areas [m²]. In eq. 4, ``v_k`` is the
vehicle's velocity *relative to the ego* (its closing speed, the "relative speed and
direction" of the paper's text) and ``θ_k`` the angle between that relative velocity and
the direction from the vehicle to the point: a car closing in on a point raises the
field there, a car keeping the ego's speed adds only its distance term, one pulling away
less. Distances are clipped at ``min_distance`` so nothing divides by zero. All
coordinates are ego-relative (x along the road, y toward higher lane ids), as in the
observation.

Where the agent reads it (:func:`field_features`; the places are ours): at the ego, and
in the two adjacent lanes beside it — the one toward the goal alongside and 10 m
behind and ahead of the ego (where a lane change lands), the other alongside — and at
the positions each lower-level class would put the ego 1, 2 and 3 s from now, for lane
keep (own lane) and lane change (target lane), with every vehicle moved on at its
sensed velocity to the same time.
"""

from __future__ import annotations

import numpy as np

from rampbench.features import field_kernel
from rampbench.scenarios.observation import EGO_FEATURES

EGO = {name: i for i, name in enumerate(EGO_FEATURES)}
LANE_WIDTH = 4.0
HORIZONS_S = (1.0, 2.0, 3.0)  # look-ahead times of the candidate positions
CLASSES = ("danger", "moderate", "safe")
# speed change [m/s] each lower-level class makes over the horizon (ours; planner classes)
CLASS_SPEED_DELTA = {"danger": 2.0, "moderate": 0.0, "safe": -3.0}
FIELD_FEATURES = (
    "E_ego", "E_l_ego", "E_s_ego", "E_k_ego",
    "E_target_alongside", "E_target_behind", "E_target_ahead", "E_other_alongside",
    *(f"E_{kind}_{c}_{int(t)}s" for kind in ("keep", "change") for c in CLASSES
      for t in HORIZONS_S),
)  # fmt: skip
TARGET_OFFSETS_M = (0.0, -10.0, 10.0)


def default_config() -> dict:
    """Constants of eqs. 2-4 (ours)."""
    return {
        "lane_width": LANE_WIDTH,  # D
        "M_solid": 1.0,  # M_l of a solid marking
        "M_dashed": 0.25,  # M_l of a dashed marking
        "R": 1.0,  # road condition factor R_l = R_s = R_k (dry road)
        "k_l": 2.0,
        "k_s": 1.0,
        "k_k1": 2.0,
        "k_k2": 0.1,  # [s/m] on the closing speed: x2.7 toward a car closing at 10 m/s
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
    points: np.ndarray,
    vehicles: np.ndarray,
    mask: np.ndarray,
    c: dict,
    ego_velocity: np.ndarray | None = None,
) -> np.ndarray:
    """E_k at ``points`` (P, 2) from vehicles (N, >=4: x, y, vx, vy), eq. 4, on each
    vehicle's velocity relative to ``ego_velocity`` (vx, vy; zero: absolute speeds)."""
    if len(vehicles) == 0:
        return np.zeros(len(points))
    rel = points[:, None, :] - vehicles[None, :, :2]  # vehicle -> point
    dist = np.linalg.norm(rel, axis=-1)
    d = np.maximum(dist, c["min_distance"])
    ego_v = np.zeros(2) if ego_velocity is None else np.asarray(ego_velocity, dtype=float)
    vel = vehicles[None, :, 2:4] - ego_v[None, None, :]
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


def _ego_velocity(ego: np.ndarray) -> np.ndarray:
    return np.array([ego[EGO["vx"]], ego[EGO["vy"]]], dtype=float)


def field_at(
    obs: dict, points: np.ndarray, config: dict | None = None, horizon: float = 0.0
) -> np.ndarray:
    """(E_l, E_s, E_k) at ego-relative ``points`` (P, 2): array (P, 3). ``horizon`` [s]:
    the vehicles moved on at their sensed velocities, relative to the ego's, to that time
    (the points are where the ego would then be, relative to where it is now)."""
    c = config or default_config()
    ego = obs["ego"]
    y_m, solid = markings_of(ego)
    e_l = lane_field(points[:, 1], y_m, solid, c)
    e_s = static_field(points, obs["statics"], obs["statics_mask"], c)
    vehicles = np.asarray(obs["vehicles"], dtype=float)
    if horizon:
        vehicles = vehicles.copy()
        vehicles[:, :2] += horizon * vehicles[:, 2:4]
    e_k = kinematic_field(points, vehicles, obs["mask"], c, _ego_velocity(ego))
    return np.stack([e_l, e_s, e_k], axis=1)


def lane_offsets(obs: dict) -> tuple[float, float]:
    """Ego-relative lateral positions of the centre lines of its own lane and of the lane
    one step toward the goal."""
    ego = obs["ego"]
    lat = float(ego[EGO["lane_offset"]])
    return -lat, float(ego[EGO["goal_direction"]]) * LANE_WIDTH - lat


def candidate_points(obs: dict, horizon: float) -> np.ndarray:
    """Where the ego would be ``horizon`` seconds from now, relative to where it is, under
    each lower-level class: lane keep (own lane centre) then lane change (target lane
    centre, reached within the horizon), danger / moderate / safe each (6, 2)."""
    v = max(float(obs["ego"][EGO["speed"]]), 0.0)
    y_keep, y_change = lane_offsets(obs)
    points = []
    for y in (y_keep, y_change):
        for level in CLASSES:
            travelled = max(0.0, v + 0.5 * CLASS_SPEED_DELTA[level]) * horizon
            points.append((travelled, y))
    return np.array(points, dtype=float)


def field_features(obs: dict, config: dict | None = None) -> np.ndarray:
    """The agent's field features, log(1 + ·) of :func:`field_values`."""
    return np.log1p(field_values(obs, config)).astype(np.float32)


def field_values(obs: dict, config: dict | None = None, compiled: bool = True) -> np.ndarray:
    """The field where the agent reads it, ordered as FIELD_FEATURES: E and its parts at
    the ego; E beside it (toward the goal alongside, 10 m behind, 10 m ahead; the other
    side alongside); E at each class's predicted position after 1, 2, 3 s, lane keep then
    lane change. ``compiled``: in one call (:mod:`rampbench.features.field_kernel`, the
    same bits); False evaluates the numpy formulas here, its test oracle."""
    if compiled:
        return _compiled_values(obs, config or default_config())
    y_keep, y_change = lane_offsets(obs)
    y_other = y_keep - (y_change - y_keep)
    now = np.array([(0.0, 0.0), *((dx, y_change) for dx in TARGET_OFFSETS_M), (0.0, y_other)])
    parts = field_at(obs, now, config)
    out = [parts[0].sum(), *parts[0], *parts[1:].sum(axis=1)]
    by_horizon = [field_at(obs, candidate_points(obs, t), config, t).sum(axis=1)
                  for t in HORIZONS_S]  # fmt: skip
    for k in range(6):  # keep danger / moderate / safe, change danger / moderate / safe
        out.extend(float(e[k]) for e in by_horizon)
    return np.asarray(out, dtype=float)


_LANE_KEYS = [EGO[k] for k in ("lane_offset", "goal_direction", "left_marking",
                               "right_marking", "left_solid", "right_solid")]  # fmt: skip
_MOTION_KEYS = [EGO[k] for k in ("speed", "vx", "vy")]
_TARGET_OFFSETS = np.array(TARGET_OFFSETS_M)
_HORIZONS = np.array(HORIZONS_S)
_SPEED_DELTAS = np.array([CLASS_SPEED_DELTA[c] for c in CLASSES])


def _compiled_values(obs: dict, config: dict) -> np.ndarray:
    ego = obs["ego"]
    return field_kernel.field_values(
        ego[_LANE_KEYS], ego[_MOTION_KEYS], obs["statics"], obs["statics_mask"],
        obs["vehicles"], obs["mask"], field_kernel.constants(config), _TARGET_OFFSETS,
        _HORIZONS, _SPEED_DELTAS, LANE_WIDTH,
    )  # fmt: skip


def field_grid(obs: dict, xs: np.ndarray, ys: np.ndarray, config: dict | None = None) -> np.ndarray:
    """E on a grid of ego-relative points (len(ys), len(xs)): the paper's Fig. 2."""
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    return field_at(obs, points, config).sum(axis=1).reshape(len(ys), len(xs))
