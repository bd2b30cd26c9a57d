"""The agent's safety-field features (eqs. 1-4) in one compiled call, equal to the numpy
formulas of :mod:`rampbench.features.safety_field` to the bit.

:func:`safety_field.field_features` evaluates eqs. 2-4 at 23 points (5 now, 6 at each of
3 horizons) through some forty small numpy calls, about half a millisecond per decision,
paid once per training decision and once per greedy one. Here the same arithmetic runs
in one loop, in the order numpy evaluates it:

- every product and quotient left to right as the numpy expressions write them, in the
  dtypes numpy gives them (the static objects' ``mask x footprint x R`` in float32, as a
  float32 array times a Python float is; the rest float64);
- ``x ** k`` through numpy's fast paths for a scalar exponent (``x * x`` for 2, ``sqrt``
  for 0.5, ...), which ``pow`` does not round alike;
- a row sum as numpy's pairwise summation (8 partial sums from 8 terms on, combined
  pairwise, the rest added in order), the 2-vector norms as ``sqrt(x*x + y*y)``;
- ``exp`` and ``sqrt`` are libm's in both.

``tests/test_features.py`` holds the numpy version as the oracle over random scenes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

CONSTANTS = ("lane_width", "M_solid", "M_dashed", "R", "k_l", "k_s", "k_k1", "k_k2",
             "vehicle_area", "min_distance")  # fmt: skip


def constants(config: dict) -> np.ndarray:
    """A field configuration (``safety_field.default_config``) as the kernel reads it."""
    return np.array([float(config[k]) for k in CONSTANTS])


@njit(cache=True, inline="always")
def _power(x: float, k: float) -> float:
    """numpy's ``array ** k`` for a scalar ``k``: its fast paths, else ``pow``."""
    if k == 2.0:
        return x * x
    if k == 1.0:
        return x
    if k == 0.5:
        return math.sqrt(x)
    if k == -1.0:
        return 1.0 / x
    if k == 0.0:
        return 1.0
    return x**k


@njit(cache=True)
def _pairwise_sum(terms: np.ndarray, n: int) -> float:
    """numpy's sum of ``terms[:n]`` (its pairwise summation below 128 terms)."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += terms[i]
        return total
    r = terms[:8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += terms[i + j]
        i += 8
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        total += terms[i]
        i += 1
    return total


@njit(cache=True)
def _field_at(
    px: float,
    py: float,
    markings: np.ndarray,
    marking_weight: np.ndarray,
    statics: np.ndarray,
    statics_mask: np.ndarray,
    vehicles: np.ndarray,
    mask: np.ndarray,
    horizon: float,
    ego_vx: float,
    ego_vy: float,
    c: np.ndarray,
    terms: np.ndarray,
) -> tuple[float, float, float]:
    """(E_l, E_s, E_k) at one ego-relative point, as ``safety_field.field_at``; ``c`` in
    CONSTANTS order, ``terms`` scratch for the sums."""
    r_road, k_l, k_s, k_k1, k_k2 = c[3], c[4], c[5], c[6], c[7]
    area, min_d = c[8], c[9]
    half = c[0] / 2
    for j in range(len(markings)):
        clipped = max(half - abs(py - markings[j]), 0.0)
        terms[j] = marking_weight[j] * r_road * _power(clipped, k_l)
    e_l = _pairwise_sum(terms, len(markings))
    e_s = 0.0
    if len(statics):
        for j in range(len(statics)):
            dx, dy = px - np.float64(statics[j, 0]), py - np.float64(statics[j, 1])
            d = max(math.sqrt(dx * dx + dy * dy), min_d)
            weight = statics_mask[j] * (statics[j, 2] * np.float32(2.0)) * np.float32(r_road)
            terms[j] = np.float64(weight) * _power(1.0 / d, k_s)
        e_s = _pairwise_sum(terms, len(statics))
    e_k = 0.0
    if len(vehicles):
        scale = area * r_road
        for j in range(len(vehicles)):
            x = np.float64(vehicles[j, 0])
            y = np.float64(vehicles[j, 1])
            vx, vy = np.float64(vehicles[j, 2]), np.float64(vehicles[j, 3])
            if horizon:
                x += horizon * vx
                y += horizon * vy
            rx, ry = px - x, py - y
            dist = math.sqrt(rx * rx + ry * ry)
            d = max(dist, min_d)
            rvx, rvy = vx - ego_vx, vy - ego_vy
            speed = math.sqrt(rvx * rvx + rvy * rvy)
            cos_theta = 0.0
            if speed > 1e-6 and dist > 1e-6:
                cos_theta = (rx * rvx + ry * rvy) / max(speed * dist, 1e-9)
            e = scale * _power(1.0 / d, k_k1) * math.exp(k_k2 * speed * cos_theta)
            terms[j] = np.float64(mask[j]) * e
        e_k = _pairwise_sum(terms, len(vehicles))
    return e_l, e_s, e_k


@njit(cache=True)
def field_values(
    lanes: np.ndarray,
    ego_motion: np.ndarray,
    statics: np.ndarray,
    statics_mask: np.ndarray,
    vehicles: np.ndarray,
    mask: np.ndarray,
    c: np.ndarray,
    target_offsets: np.ndarray,
    horizons: np.ndarray,
    speed_deltas: np.ndarray,
    lane_width_m: float,
) -> np.ndarray:
    """The values ``field_features`` takes log(1 + ·) of, in FIELD_FEATURES' order.

    ``lanes``: the ego's lateral offset, goal direction, left / right marking distances
    and their solidity; ``ego_motion``: speed, vx, vy; ``c``: :func:`constants`;
    ``speed_deltas``: each lower-level class's, danger / moderate / safe."""
    lat, goal = np.float64(lanes[0]), np.float64(lanes[1])
    left, right = np.float64(lanes[2]), np.float64(lanes[3])
    y_keep, y_change = -lat, goal * lane_width_m - lat
    y_other = y_keep - (y_change - y_keep)
    markings = np.array([-left - lane_width_m, -left, right, right + lane_width_m])
    # the outer markings' types are unknown to the ego: dashed
    marking_weight = np.array([c[2], c[1] if lanes[4] > 0.5 else c[2],
                               c[1] if lanes[5] > 0.5 else c[2], c[2]])  # fmt: skip
    ego_vx, ego_vy = np.float64(ego_motion[1]), np.float64(ego_motion[2])
    terms = np.empty(max(4, len(statics), len(vehicles)))
    out = np.empty(8 + 6 * len(horizons))
    # now: the ego, the goal-side lane alongside / behind / ahead, the other side alongside
    now_x = np.array([0.0, target_offsets[0], target_offsets[1], target_offsets[2], 0.0])
    now_y = np.array([0.0, y_change, y_change, y_change, y_other])
    for p in range(5):
        e_l, e_s, e_k = _field_at(now_x[p], now_y[p], markings, marking_weight, statics,
                                  statics_mask, vehicles, mask, 0.0, ego_vx, ego_vy, c,
                                  terms)  # fmt: skip
        if p == 0:
            out[0] = (e_l + e_s) + e_k
            out[1], out[2], out[3] = e_l, e_s, e_k
        else:
            out[3 + p] = (e_l + e_s) + e_k
    v = max(np.float64(ego_motion[0]), 0.0)
    n_h = len(horizons)
    for h in range(n_h):
        t = horizons[h]
        for kind in range(2):  # lane keep, then lane change
            y = y_keep if kind == 0 else y_change
            for level in range(3):  # danger, moderate, safe
                travelled = max(0.0, v + 0.5 * speed_deltas[level]) * t
                e_l, e_s, e_k = _field_at(travelled, y, markings, marking_weight, statics,
                                          statics_mask, vehicles, mask, t, ego_vx, ego_vy, c,
                                          terms)  # fmt: skip
                out[8 + (3 * kind + level) * n_h + h] = (e_l + e_s) + e_k
    return out
