"""Compiled collisions: highway-env's ``RoadObject.handle_collisions`` and
``utils.are_polygons_intersecting`` as numba kernels over the traffic core's entity
arrays (:mod:`rampbench.traffic.kernels` for their columns), ported line for line in
the same order of operations as the other kernels."""

from __future__ import annotations

import numpy as np
from numba import njit

from rampbench.traffic.kernels import (
    CHECK_COLLISIONS,
    COLLIDABLE,
    CRASHED,
    DIAGONAL,
    HAS_IMPACT,
    HEADING,
    IMPACT_X,
    IMPACT_Y,
    IS_OBSTACLE,
    LENGTH,
    SOLID,
    SPEED,
    WIDTH,
    X,
    Y,
)  # fmt: skip


@njit(cache=True)
def _polygon(ef, e):
    half_l, half_w = ef[e, LENGTH] / 2, ef[e, WIDTH] / 2
    c, s = np.cos(ef[e, HEADING]), np.sin(ef[e, HEADING])
    local = ((-half_l, -half_w), (-half_l, half_w), (half_l, half_w), (half_l, -half_w))
    points = np.empty((5, 2))
    for k in range(4):
        px, py = local[k]
        points[k, 0] = c * px + -s * py + ef[e, X]
        points[k, 1] = s * px + c * py + ef[e, Y]
    points[4] = points[0]
    return points


@njit(cache=True)
def _project(points, nx, ny):
    lo = hi = points[0, 0] * nx + points[0, 1] * ny
    for k in range(1, points.shape[0]):
        p = points[k, 0] * nx + points[k, 1] * ny
        if p < lo:
            lo = p
        if p > hi:
            hi = p
    return lo, hi


@njit(cache=True)
def _interval_distance(min_a, max_a, min_b, max_b):
    return min_b - max_a if min_a < min_b else min_a - max_b


@njit(cache=True)
def polygons_intersecting(a, b, dax, day, dbx, dby):
    """utils.are_polygons_intersecting: (intersecting, will intersect, translation)."""
    intersecting = will_intersect = True
    min_distance = np.inf
    ax_ = ay_ = 0.0
    for poly in (a, b):
        stop = False
        for k in range(poly.shape[0] - 1):
            nx = -poly[k + 1, 1] + poly[k, 1]
            ny = poly[k + 1, 0] - poly[k, 0]
            norm = np.sqrt(nx * nx + ny * ny)
            nx /= norm
            ny /= norm
            min_a, max_a = _project(a, nx, ny)
            min_b, max_b = _project(b, nx, ny)
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            velocity_projection = nx * (dax - dbx) + ny * (day - dby)
            if velocity_projection < 0:
                min_a += velocity_projection
            else:
                max_a += velocity_projection
            distance = _interval_distance(min_a, max_a, min_b, max_b)
            if distance > 0:
                will_intersect = False
            if not intersecting and not will_intersect:
                stop = True
                break
            if abs(distance) < min_distance:
                min_distance = abs(distance)
                cdx = (a[0, 0] + a[1, 0] + a[2, 0] + a[3, 0]) / 4 - (
                    b[0, 0] + b[1, 0] + b[2, 0] + b[3, 0]
                ) / 4
                cdy = (a[0, 1] + a[1, 1] + a[2, 1] + a[3, 1]) / 4 - (
                    b[0, 1] + b[1, 1] + b[2, 1] + b[3, 1]
                ) / 4
                if cdx * nx + cdy * ny > 0:
                    ax_, ay_ = nx, ny
                else:
                    ax_, ay_ = -nx, -ny
        if stop:
            break
    return intersecting, will_intersect, min_distance * ax_, min_distance * ay_


@njit(cache=True)
def _handle_collision(ef, ei, a, b, dt):
    if not (ei[a, CHECK_COLLISIONS] or ei[b, CHECK_COLLISIONS]):
        return
    if not (ei[a, COLLIDABLE] and ei[b, COLLIDABLE]):
        return
    dx, dy = ef[b, X] - ef[a, X], ef[b, Y] - ef[a, Y]
    reach = (ef[a, DIAGONAL] + ef[b, DIAGONAL]) / 2 + ef[a, SPEED] * dt
    if abs(dx) > 1.000001 * reach + 1e-9:
        return  # farther apart along x alone (a margin over the rounding of the norm)
    if np.sqrt(dx * dx + dy * dy) > reach:
        return
    # (speed * direction) * dt, the order of Vehicle.velocity * dt
    sa, sb = ef[a, SPEED], ef[b, SPEED]
    intersecting, will, tx, ty = polygons_intersecting(
        _polygon(ef, a), _polygon(ef, b),
        sa * np.cos(ef[a, HEADING]) * dt, sa * np.sin(ef[a, HEADING]) * dt,
        sb * np.cos(ef[b, HEADING]) * dt, sb * np.sin(ef[b, HEADING]) * dt,
    )  # fmt: skip
    solid = ei[a, SOLID] and ei[b, SOLID]
    if will and solid:
        if ei[b, IS_OBSTACLE]:
            ef[a, IMPACT_X], ef[a, IMPACT_Y], ei[a, HAS_IMPACT] = tx, ty, 1
        elif ei[a, IS_OBSTACLE]:
            ef[b, IMPACT_X], ef[b, IMPACT_Y], ei[b, HAS_IMPACT] = tx, ty, 1
        else:
            ef[a, IMPACT_X], ef[a, IMPACT_Y], ei[a, HAS_IMPACT] = tx / 2, ty / 2, 1
            ef[b, IMPACT_X], ef[b, IMPACT_Y], ei[b, HAS_IMPACT] = -tx / 2, -ty / 2, 1
    if intersecting and solid:
        ei[a, CRASHED] = 1
        ei[b, CRASHED] = 1


@njit(cache=True)
def collide(ef, ei, n_vehicles, dt):
    """Road.step's collision pass: each vehicle against later vehicles, then objects."""
    n = ef.shape[0]
    for a in range(n_vehicles):
        for b in range(a + 1, n_vehicles):
            _handle_collision(ef, ei, a, b, dt)
        for b in range(n_vehicles, n):
            _handle_collision(ef, ei, a, b, dt)
