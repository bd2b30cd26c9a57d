"""Compiled traffic: highway-env's IDM/MOBIL vehicles, kinematic bicycle, lane lookup,
neighbour search as numba kernels over arrays (the collision test:
:mod:`rampbench.traffic.collisions`).

Every function below is a line-for-line port of the highway-env 1.12.1 code it names,
in the same order of operations, so the trajectories are those of the stock objects up
to the last bits of the transcendental functions (numpy may use SIMD versions, numba
calls libm). The Python side (:mod:`rampbench.traffic.compiled`) gathers the
road's objects into these arrays, calls the kernels and writes the results back.

Entities are the road's vehicles, then its objects (highway-env's ``vehicles +
objects`` order, which decides ties in the neighbour search and the order of
collision impacts). Lanes are the network's lanes in its iteration order, which
decides ties in the closest-lane lookup.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rampbench.numerics import clip as _clip
from rampbench.numerics import not_zero as _not_zero
from rampbench.numerics import wrap_to_pi as _wrap_to_pi

# -- entity columns -----------------------------------------------------------------
# float columns of ``ef``
X, Y, HEADING, SPEED, TARGET_SPEED, DELTA, TIMER, STEER, ACC = range(9)
LENGTH, WIDTH, DIAGONAL, IMPACT_X, IMPACT_Y = range(9, 14)
BRAKE_IMPOSED, LC_DELAY, MIN_ACC_GAIN, POLITENESS = range(14, 18)
# the driver's own IDM parameters (highway-env's class constants for a stock driver)
TIME_WANTED, DISTANCE_WANTED, COMFORT_ACC, COMFORT_DEC = range(18, 22)
# cooperation toward vehicles entering the lane (traffic.drivers; < 0: highway-env's
# driver, who takes any of them as its leader at once), reaction time, time watched
COOPERATION, REACTION, WATCH_T = range(22, 25)
N_EF = 25
# int columns of ``ei``
LANE, TARGET_LANE, KIND, IS_VEHICLE, IS_CONTROLLED, CRASHED, HAS_IMPACT = range(7)
NEXT_TARGET, SOLID, IS_OBSTACLE, CHECK_COLLISIONS, COLLIDABLE, LANE_CHANGE = range(7, 13)
VID, WATCH = 13, 14  # the vehicle's id; the id of the entering vehicle it watches (-1)
N_EI = 15
# KIND: who moves the entity. PYTHON: its own act and step (parked vehicles); KINEMATIC:
# its own act (the ego's controllers), highway-env's Vehicle.step here; IDM / MERGING:
# act and step here
PYTHON, IDM, MERGING, KINEMATIC = 0, 1, 2, 3
NO_TARGET = -2  # NEXT_TARGET: follow_road keeps the target lane

# -- lane columns ---------------------------------------------------------------------
SX, SY, DX, DY, LX, LY, L_HEADING, L_LENGTH, L_WIDTH, AMP, PULS, PHASE, LIMIT = range(13)
N_LF = 13
SINE, FORBIDDEN, ROAD, SIDE_A, SIDE_B, N_SEARCH = range(6)
N_LI = 6
MAX_SEARCH = 8
VEHICLE_LENGTH = 5.0  # AbstractLane.VEHICLE_LENGTH

# -- constants ``c`` (IDMVehicle / ControlledVehicle / Vehicle class attributes) -----
(
    C_ACC_MAX, C_TAU_PURSUIT, C_KP_LATERAL, C_KP_HEADING, C_MAX_STEERING, C_MAX_SPEED,
    C_MIN_SPEED,
) = range(7)  # fmt: skip
N_C = 7
ENTERING_SPEED = 0.1  # [m/s] toward the lane's centre: slower is not entering


# -- lanes (highway_env.road.lane) ------------------------------------------------------
@njit(cache=True)
def local_coordinates(lf, li, lane, x, y):
    """StraightLane / SineLane.local_coordinates."""
    dx = x - lf[lane, SX]
    dy = y - lf[lane, SY]
    s = dx * lf[lane, DX] + dy * lf[lane, DY]
    r = dx * lf[lane, LX] + dy * lf[lane, LY]
    if li[lane, SINE]:
        r = r - lf[lane, AMP] * np.sin(lf[lane, PULS] * s + lf[lane, PHASE])
    return s, r


@njit(cache=True)
def heading_at(lf, li, lane, s):
    h = lf[lane, L_HEADING]
    if li[lane, SINE]:
        h = h + np.arctan(
            lf[lane, AMP] * lf[lane, PULS] * np.cos(lf[lane, PULS] * s + lf[lane, PHASE])
        )
    return h


@njit(cache=True)
def closest_lane(lf, li, x, y, heading):
    """RoadNetwork.get_closest_lane_index with a heading: the first lane of least
    ``distance_with_heading``."""
    best, best_d = -1, np.inf
    for lane in range(lf.shape[0]):
        s, r = local_coordinates(lf, li, lane, x, y)
        d = abs(r) + max(s - lf[lane, L_LENGTH], 0.0) + max(0.0 - s, 0.0)
        if not d < best_d:
            continue  # the angle term is >= 0 and rounding is monotone: d cannot win
        angle = abs(_wrap_to_pi(heading - heading_at(lf, li, lane, s)))
        d = d + 1.0 * angle
        if d < best_d:
            best, best_d = lane, d
    return best


@njit(cache=True)
def _lane_distance(ef, ei, lf, li, a, b):
    """Vehicle.lane_distance_to: b's coordinate minus a's, on a's lane."""
    lane = ei[a, LANE]
    sb, _ = local_coordinates(lf, li, lane, ef[b, X], ef[b, Y])
    sa, _ = local_coordinates(lf, li, lane, ef[a, X], ef[a, Y])
    return sb - sa


# -- Road.neighbour_vehicles (neighbour_vehicles_connected_lanes=True) -------------------
@njit(cache=True)
def _on_lane(lf, lane, s, lat, margin):
    """AbstractLane.on_lane with a lateral ``margin`` (the neighbour search's: 1 m)."""
    return abs(lat) <= lf[lane, L_WIDTH] / 2 + margin and (
        -VEHICLE_LENGTH <= s < lf[lane, L_LENGTH] + VEHICLE_LENGTH
    )


@njit(cache=True)
def neighbours(ef, ei, lf, li, search, offsets, me, lane):
    s, _ = local_coordinates(lf, li, lane, ef[me, X], ef[me, Y])
    s_front = s_rear = 0.0
    front = rear = -1
    for v in range(ef.shape[0]):
        if v == me:
            continue
        for k in range(li[lane, N_SEARCH]):
            sl = search[lane, k]
            s_v, lat_v = local_coordinates(lf, li, sl, ef[v, X], ef[v, Y])
            if not _on_lane(lf, sl, s_v, lat_v, 1.0):
                continue
            s_v += offsets[lane, k]
            if s <= s_v and (front < 0 or s_v <= s_front):
                s_front, front = s_v, v
            if s_v < s and (rear < 0 or s_v > s_rear):
                s_rear, rear = s_v, v
    return front, rear


@njit(cache=True)
def lead_and_offset(ef, ei, lf, li, search, offsets, me, target):
    """(lateral offset to lane ``target``, gap to the leader in ``me``'s lane, its speed)
    for the trace: LaneTable.local_coordinates, Road.neighbour_vehicles and
    Vehicle.lane_distance_to (NaN without a leader)."""
    _, lat = local_coordinates(lf, li, target, ef[me, X], ef[me, Y])
    front, _ = neighbours(ef, ei, lf, li, search, offsets, me, ei[me, LANE])
    if front < 0:
        return lat, np.nan, np.nan
    return lat, _lane_distance(ef, ei, lf, li, me, front), ef[front, SPEED]


# -- a driver's leader, with its cooperation (traffic.drivers) -------------------------
@njit(cache=True)
def entering_speed(ef, lf, li, other, lane, s_on, lat):
    """(speed toward the centre of ``lane``, heading relative to it) of ``other``, at
    ``s_on`` and ``lat`` off that centre."""
    relative = ef[other, HEADING] - heading_at(lf, li, lane, s_on)
    lateral = ef[other, SPEED] * np.sin(relative)  # toward +lat
    return (-lateral if lat > 0.0 else lateral), relative


@njit(cache=True)
def yields(ef, lf, li, me, other, s_me, s_other, s_on, lat, lane):
    """Does driver ``me`` (at ``s_me`` on its lane) take ``other`` (at ``s_other`` on the
    driver's lane; at ``s_on`` and ``lat`` off the centre of the searched lane ``lane``
    it is near), which is entering the driver's lane, as its leader?
    The entering vehicle reaches the lane in ``t_in``; it must get there first (lead
    the driver then, Bouton et al.'s condition), by at least ``(1 - c)`` of the gap the
    driver wants behind it (IDM's desired gap): c = 1 yields to any lead, c = 0 never."""
    c = ef[me, COOPERATION]
    if not c > 0.0:
        return False
    toward, relative = entering_speed(ef, lf, li, other, lane, s_on, lat)
    t_in = max(abs(lat) - lf[lane, L_WIDTH] / 2, 0.0) / toward
    lead = s_other + ef[other, SPEED] * np.cos(relative) * t_in - (s_me + ef[me, SPEED] * t_in)
    return lead > 0.0 and lead >= (1.0 - c) * desired_gap(ef, me, me, other)


@njit(cache=True)
def cooperative_leader(ef, ei, lf, li, search, offsets, me, lane):
    """The leader of a driver with a cooperation level: the nearest vehicle (or object)
    ahead that is in ``lane`` (its closest lane is the searched lane it is on), or the
    nearest vehicle ahead entering the lane — in the lane beside it or within its edge's
    metre, not in it, moving toward its centre — if nearer, once the driver has watched
    it for its reaction time and :func:`yields` to it; -1: none. Updates the watch."""
    s, _ = local_coordinates(lf, li, lane, ef[me, X], ef[me, Y])
    front = entering = -1
    s_front = s_entering = on_entering = lat_entering = 0.0
    lane_entering = -1
    for v in range(ef.shape[0]):
        if v == me:
            continue
        found = near = False
        inside = not ei[v, IS_VEHICLE]
        s_found = s_near = on_near = lat_near = 0.0
        lane_near = -1
        for k in range(li[lane, N_SEARCH]):
            sl = search[lane, k]
            s_v, lat_v = local_coordinates(lf, li, sl, ef[v, X], ef[v, Y])
            if not _on_lane(lf, sl, s_v, lat_v, lf[sl, L_WIDTH]):
                continue
            if not near:
                near = True
                s_near, on_near, lat_near, lane_near = s_v + offsets[lane, k], s_v, lat_v, sl
            if not _on_lane(lf, sl, s_v, lat_v, 1.0):
                continue
            if not found:
                found, s_found = True, s_v + offsets[lane, k]
            if ei[v, LANE] == sl:
                inside = True
        if inside:
            if found and s_found >= s and (front < 0 or s_found < s_front):
                front, s_front = v, s_found
        elif (
            near
            and ei[v, IS_VEHICLE]
            and s_near >= s
            and (entering < 0 or s_near < s_entering)
            and entering_speed(ef, lf, li, v, lane_near, on_near, lat_near)[0] >= ENTERING_SPEED
        ):
            entering, s_entering = v, s_near
            on_entering, lat_entering, lane_entering = on_near, lat_near, lane_near
    watched = ei[entering, VID] if entering >= 0 else -1
    if watched != ei[me, WATCH]:
        ei[me, WATCH] = watched
        ef[me, WATCH_T] = 0.0
    if (
        entering >= 0
        and (front < 0 or s_entering < s_front)
        and ef[me, WATCH_T] >= ef[me, REACTION]
        and yields(ef, lf, li, me, entering, s, s_entering, on_entering, lat_entering,
                   lane_entering)
    ):  # fmt: skip
        return entering
    return front


# -- IDMVehicle ---------------------------------------------------------------------------
@njit(cache=True)
def desired_gap(ef, me, ego, front):
    """IDMVehicle.desired_gap of ``me``'s model for ``ego`` behind ``front``."""
    ab = -ef[me, COMFORT_ACC] * ef[me, COMFORT_DEC]
    ch, sh = np.cos(ef[ego, HEADING]), np.sin(ef[ego, HEADING])
    cf, sf = np.cos(ef[front, HEADING]), np.sin(ef[front, HEADING])
    dv = (ef[ego, SPEED] * ch - ef[front, SPEED] * cf) * ch + (
        ef[ego, SPEED] * sh - ef[front, SPEED] * sf
    ) * sh
    speed = ef[ego, SPEED]
    return ef[me, DISTANCE_WANTED] + speed * ef[me, TIME_WANTED] + speed * dv / (2 * np.sqrt(ab))


@njit(cache=True)
def idm_acceleration(ef, ei, lf, li, c, me, ego, front):
    """IDMVehicle.acceleration of ``me``'s model for vehicle ``ego`` behind ``front``."""
    if ego < 0 or not ei[ego, IS_VEHICLE]:
        return 0.0
    target = ef[ego, TARGET_SPEED]
    lane = ei[ego, LANE]
    if lane >= 0 and not np.isnan(lf[lane, LIMIT]):
        target = _clip(target, 0.0, lf[lane, LIMIT])
    ratio = max(ef[ego, SPEED], 0.0) / abs(_not_zero(target))
    acceleration = ef[me, COMFORT_ACC] * (1 - ratio ** ef[me, DELTA])
    if front >= 0:
        d = _lane_distance(ef, ei, lf, li, ego, front)
        gap = desired_gap(ef, me, ego, front) / _not_zero(d)
        acceleration -= ef[me, COMFORT_ACC] * (gap * gap)
    return acceleration


@njit(cache=True)
def _reachable(ef, lf, li, lane, me):
    """AbstractLane.is_reachable_from."""
    if li[lane, FORBIDDEN]:
        return False
    s, r = local_coordinates(lf, li, lane, ef[me, X], ef[me, Y])
    return abs(r) <= 2 * lf[lane, L_WIDTH] and 0 <= s < lf[lane, L_LENGTH] + VEHICLE_LENGTH


@njit(cache=True)
def mobil(ef, ei, lf, li, c, search, offsets, me, lane):
    """IDMVehicle.mobil for a vehicle without a route."""
    new_pre, new_fol = neighbours(ef, ei, lf, li, search, offsets, me, lane)
    new_fol_a = idm_acceleration(ef, ei, lf, li, c, me, new_fol, new_pre)
    new_fol_pred_a = idm_acceleration(ef, ei, lf, li, c, me, new_fol, me)
    if new_fol_pred_a < -ef[me, BRAKE_IMPOSED]:
        return False
    old_pre, old_fol = neighbours(ef, ei, lf, li, search, offsets, me, ei[me, LANE])
    self_pred_a = idm_acceleration(ef, ei, lf, li, c, me, me, new_pre)
    self_a = idm_acceleration(ef, ei, lf, li, c, me, me, old_pre)
    old_fol_a = idm_acceleration(ef, ei, lf, li, c, me, old_fol, me)
    old_fol_pred_a = idm_acceleration(ef, ei, lf, li, c, me, old_fol, old_pre)
    jerk = (
        self_pred_a
        - self_a
        + ef[me, POLITENESS] * (new_fol_pred_a - new_fol_a + old_fol_pred_a - old_fol_a)
    )
    return not jerk < ef[me, MIN_ACC_GAIN]


@njit(cache=True)
def _side_lanes(li, lane):
    return li[lane, SIDE_A], li[lane, SIDE_B]


@njit(cache=True)
def change_lane_policy(ef, ei, lf, li, c, search, offsets, n_vehicles, me):
    """IDMVehicle.change_lane_policy."""
    lane, target = ei[me, LANE], ei[me, TARGET_LANE]
    if lane != target:
        # on the right road but in the wrong lane: abort if someone else is already
        # changing into the same lane too close
        if li[lane, ROAD] == li[target, ROAD]:
            for v in range(n_vehicles):
                if (
                    v != me
                    and ei[v, LANE] != target
                    and ei[v, IS_CONTROLLED]
                    and ei[v, TARGET_LANE] == target
                ):
                    d = _lane_distance(ef, ei, lf, li, me, v)
                    d_star = desired_gap(ef, me, me, v)
                    if 0 < d < d_star:
                        ei[me, TARGET_LANE] = lane
                        break
        return
    if not ef[me, LC_DELAY] < ef[me, TIMER]:  # utils.do_every
        return
    ef[me, TIMER] = 0.0
    for side in _side_lanes(li, lane):
        if side < 0 or not _reachable(ef, lf, li, side, me):
            continue
        if abs(ef[me, SPEED]) < 1:
            continue
        if mobil(ef, ei, lf, li, c, search, offsets, me, side):
            ei[me, TARGET_LANE] = side


@njit(cache=True)
def merging_lane_policy(ef, ei, lf, li, c, search, offsets, n_vehicles, me):
    """rampbench's MergingVehicle.change_lane_policy: mandatory on a forbidden lane."""
    lane = ei[me, LANE]
    if lane != ei[me, TARGET_LANE] or not li[lane, FORBIDDEN]:
        change_lane_policy(ef, ei, lf, li, c, search, offsets, n_vehicles, me)
        return
    limit = -ef[me, BRAKE_IMPOSED]
    for side in _side_lanes(li, lane):
        if side < 0:
            continue
        new_front, new_rear = neighbours(ef, ei, lf, li, search, offsets, me, side)
        braking = idm_acceleration(ef, ei, lf, li, c, me, new_rear, me)
        own = idm_acceleration(ef, ei, lf, li, c, me, me, new_front)
        if braking >= limit and own >= limit:
            ei[me, TARGET_LANE] = side
            return


@njit(cache=True)
def steering_control(ef, lf, li, c, me, target):
    """ControlledVehicle.steering_control (as FastIDMVehicle computes it)."""
    s, r = local_coordinates(lf, li, target, ef[me, X], ef[me, Y])
    speed = ef[me, SPEED]
    future_heading = heading_at(lf, li, target, s + speed * c[C_TAU_PURSUIT])
    lateral_speed_command = -c[C_KP_LATERAL] * r
    heading_command = np.arcsin(_clip(lateral_speed_command / _not_zero(speed), -1.0, 1.0))
    heading_ref = future_heading + _clip(heading_command, -np.pi / 4, np.pi / 4)
    heading_rate_command = c[C_KP_HEADING] * _wrap_to_pi(heading_ref - ef[me, HEADING])
    slip = np.arcsin(_clip(ef[me, LENGTH] / 2 / _not_zero(speed) * heading_rate_command, -1.0, 1.0))
    steering = np.arctan(2 * np.tan(slip))
    return _clip(steering, -c[C_MAX_STEERING], c[C_MAX_STEERING])


@njit(cache=True)
def act(ef, ei, lf, li, c, search, offsets, n_vehicles, lo, hi):
    """IDMVehicle.act for the compiled vehicles among ``lo .. hi-1``, in order (a vehicle
    sees the lane decisions of those before it, as in Road.act)."""
    for me in range(lo, hi):
        kind = ei[me, KIND]
        if (kind != IDM and kind != MERGING) or ei[me, CRASHED]:
            continue
        if ei[me, NEXT_TARGET] != NO_TARGET:  # follow_road, resolved in Python
            ei[me, TARGET_LANE] = ei[me, NEXT_TARGET]
        if ei[me, LANE_CHANGE]:
            if kind == MERGING:
                merging_lane_policy(ef, ei, lf, li, c, search, offsets, n_vehicles, me)
            else:
                change_lane_policy(ef, ei, lf, li, c, search, offsets, n_vehicles, me)
        target = ei[me, TARGET_LANE]
        steering = steering_control(ef, lf, li, c, me, target)
        steering = _clip(steering, -c[C_MAX_STEERING], c[C_MAX_STEERING])
        if kind == IDM and ef[me, COOPERATION] >= 0.0:
            front = cooperative_leader(ef, ei, lf, li, search, offsets, me, ei[me, LANE])
        else:
            front, _ = neighbours(ef, ei, lf, li, search, offsets, me, ei[me, LANE])
        acceleration = idm_acceleration(ef, ei, lf, li, c, me, me, front)
        if ei[me, LANE] != target:
            front, _ = neighbours(ef, ei, lf, li, search, offsets, me, target)
            acceleration = min(acceleration, idm_acceleration(ef, ei, lf, li, c, me, me, front))
        ef[me, STEER] = steering
        ef[me, ACC] = _clip(acceleration, -c[C_ACC_MAX], c[C_ACC_MAX])


@njit(cache=True)
def after_end(ef, ei, lf, li, n_vehicles):
    """Compiled vehicles whose target lane ends here (ControlledVehicle.follow_road)."""
    flags = np.zeros(n_vehicles, dtype=np.bool_)
    for me in range(n_vehicles):
        if (ei[me, KIND] == IDM or ei[me, KIND] == MERGING) and not ei[me, CRASHED]:
            lane = ei[me, TARGET_LANE]
            s, _ = local_coordinates(lf, li, lane, ef[me, X], ef[me, Y])
            flags[me] = s > lf[lane, L_LENGTH] - VEHICLE_LENGTH / 2
    return flags


@njit(cache=True)
def step(ef, ei, lf, li, c, n_vehicles, dt):
    """IDMVehicle.step (timer, then Vehicle.step) of every IDM / MERGING vehicle and
    Vehicle.step of every KINEMATIC one."""
    for me in range(n_vehicles):
        kind = ei[me, KIND]
        if kind == PYTHON:
            continue
        if kind != KINEMATIC:
            ef[me, TIMER] += dt
            ef[me, WATCH_T] += dt
        # Vehicle.clip_actions
        if ei[me, CRASHED]:
            ef[me, STEER] = 0.0
            ef[me, ACC] = -1.0 * ef[me, SPEED]
        speed = ef[me, SPEED]
        if speed > c[C_MAX_SPEED]:
            ef[me, ACC] = min(ef[me, ACC], 1.0 * (c[C_MAX_SPEED] - speed))
        elif speed < c[C_MIN_SPEED]:
            ef[me, ACC] = max(ef[me, ACC], 1.0 * (c[C_MIN_SPEED] - speed))
        beta = np.arctan(1 / 2 * np.tan(ef[me, STEER]))
        heading = ef[me, HEADING]
        ef[me, X] += speed * np.cos(heading + beta) * dt
        ef[me, Y] += speed * np.sin(heading + beta) * dt
        if ei[me, HAS_IMPACT]:
            ef[me, X] += ef[me, IMPACT_X]
            ef[me, Y] += ef[me, IMPACT_Y]
            ei[me, CRASHED] = 1
            ei[me, HAS_IMPACT] = 0
        ef[me, HEADING] = heading + speed * np.sin(beta) / (ef[me, LENGTH] / 2) * dt
        ef[me, SPEED] = speed + ef[me, ACC] * dt
        if kind != KINEMATIC and ef[me, SPEED] < 0.0:
            ef[me, SPEED] = 0.0  # ForwardIDMVehicle.step: traffic stops, never reverses
        ei[me, LANE] = closest_lane(lf, li, ef[me, X], ef[me, Y], ef[me, HEADING])


# -- readout ------------------------------------------------------------------------
@njit(cache=True)
def truth_states(ef, ei, rows, lane_ids, cos_h, sin_h):
    """States ``[x, y, vx, vy, ax, ay, lane id]`` and target lane ids of the entities
    ``rows`` (``lane_ids``: the scenario's id per lane; a vehicle without a target lane
    targets its own). ``cos_h`` / ``sin_h``: their headings' cosines and sines, from
    numpy as the object path takes them, so that both paths' messages agree to the bit."""
    n = len(rows)
    states = np.empty((n, 7))
    target = np.empty(n)
    for i in range(n):
        r = rows[i]
        speed, acc = ef[r, SPEED], ef[r, ACC]
        lane_id = lane_ids[ei[r, LANE]]
        states[i, 0] = ef[r, X]
        states[i, 1] = ef[r, Y]
        states[i, 2] = speed * cos_h[i]
        states[i, 3] = speed * sin_h[i]
        states[i, 4] = acc * cos_h[i]
        states[i, 5] = acc * sin_h[i]
        states[i, 6] = lane_id
        t = ei[r, TARGET_LANE]
        target[i] = lane_ids[t] if t >= 0 else lane_id
    return states, target
