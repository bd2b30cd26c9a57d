"""Car following at the simulation rate: the ceiling on the ego's acceleration that keeps
it behind the sensed leader(s) and stops it before a lane end.

Every method's commands pass through it (hierarchical and ``command`` mode alike): the
PID loop tracks the desired speed, and the acceleration actually applied is
``min(PID, car following)``. It reads the ego's sensed view (the Kalman tracks of the
V2V messages), never the ground truth.

* Leaders: IDM (Treiber et al. 2000) on the bumper gap to the nearest sensed vehicle
  ahead in the ego's lane and, while changing lanes, in the target lane — or entering
  one of them, as its V2V lane intention announces — with the command's time headway;
  a stationary vehicle is a leader like any other. A car in another lane that the ego
  would sideswipe (still off its lane's centre after a change) is passed at a crawl.
* A lane end (the acceleration lane's, in cut-in) is met with a late, firm stop at
  ``stop_margin_m`` before it, not with IDM's wall (which crawls to it from 100 m out);
  while the ego changes out of that lane it binds only as a last resort
  (``emergency_decel``), and not at all once the ego is in the other lane.

Constants are ours (IDM's usual ones where it has them).
"""

from __future__ import annotations

import math

import numpy as np

VEHICLE_LENGTH = 5.0


def default_config() -> dict:
    return {
        "a_max": 3.0,  # [m/s^2] IDM's maximum acceleration (= the ego's PID limit)
        "b_comfort": 4.0,  # [m/s^2] IDM's comfortable deceleration
        "min_gap_m": 3.0,  # IDM's jam distance s0, bumper to bumper
        "delta": 4.0,
        "stop_margin_m": 3.0,  # stop this far before a lane end
        "stop_decel": 2.0,  # start braking for a lane end once this is needed [m/s^2]
        "lateral_clearance_m": 2.2,  # a car this close sideways is passed at a crawl
        "pass_speed": 3.0,  # [m/s]
        "pass_lookahead_m": 10.0,  # ... from this far behind it (bumper to bumper)
        "emergency_decel": 5.0,  # ... while changing out of that lane: only as a last resort
    }


def idm_acceleration(
    v: float, v0: float, gap: float, v_lead: float, headway: float, c: dict
) -> float:
    """IDM acceleration behind a leader ``gap`` metres ahead (bumper to bumper)."""
    s_star = c["min_gap_m"] + max(
        0.0, v * headway + v * (v - v_lead) / (2.0 * math.sqrt(c["a_max"] * c["b_comfort"]))
    )
    free = 1.0 - (max(v, 0.0) / max(v0, 0.1)) ** c["delta"]
    return float(c["a_max"] * (free - (s_star / max(gap, 0.1)) ** 2))


def lane_end_acceleration(v: float, distance: float, threshold: float, c: dict) -> float:
    """The braking that stops ``stop_margin_m`` before a lane end ``distance`` ahead, once
    it exceeds ``threshold`` [m/s^2] (+inf: no constraint yet)."""
    room = distance - c["stop_margin_m"]
    if room <= 0.5:
        return -1e3  # at the line: stop now
    needed = v * v / (2.0 * room)
    return -needed if needed > threshold else math.inf


def leader(view: dict[str, np.ndarray], lane: int) -> tuple[float, float] | None:
    """(bumper gap, speed) of the nearest sensed vehicle ahead that is in ``lane`` or
    entering it (its V2V lane intention, ``announced``, is that lane, and it moves)."""
    rel_x = view["rel_x"]
    # a car that has all but stopped in its own lane while announcing ours (a stalled
    # merger at a lane end) barely moves sideways: the sideswipe crawl covers it, and
    # waiting for it would deadlock both
    entering = (view["announced"] == lane) & (view["speed"] > 2.0)
    ahead = ((view["lane"] == lane) | entering) & (rel_x > 0.0)
    if not ahead.any():
        return None
    k = int(np.argmin(np.where(ahead, rel_x, np.inf)))
    return float(rel_x[k] - VEHICLE_LENGTH), float(view["speed"][k])


def sideswipe_ceiling(v: float, view: dict[str, np.ndarray], c: dict) -> float:
    """A crawl past a car in another lane that is laterally within ``lateral_clearance_m``
    and overlapping ahead (the ego still off its lane's centre after a change): the ego
    may pass it at ``pass_speed`` at most, slowly enough to finish centring first. A
    stop would deadlock, since a stopped car cannot steer."""
    close = (
        (np.abs(view["rel_y"]) < c["lateral_clearance_m"])
        & (view["rel_x"] > 0.0)
        & (view["rel_x"] < VEHICLE_LENGTH + c["pass_lookahead_m"])
    )
    if not close.any():
        return math.inf
    return c["a_max"] * (c["pass_speed"] - v)


def acceleration_ceiling(
    v: float,
    v0: float,
    headway: float,
    view: dict[str, np.ndarray],
    lane: int,
    target_lane: int,
    to_lane_end: float | None,
    c: dict,
) -> float:
    """The largest acceleration car following allows now [m/s^2]; ``view``: the sensed
    tracks (``rel_x``, ``rel_y``, ``lane``, ``announced``, ``speed`` arrays)."""
    ceiling = math.inf
    for ln in {lane, target_lane}:
        lead = leader(view, ln)
        if lead is not None:
            ceiling = min(ceiling, idm_acceleration(v, v0, lead[0], lead[1], headway, c))
    ceiling = min(ceiling, sideswipe_ceiling(v, view, c))
    if to_lane_end is not None:
        threshold = c["stop_decel"] if target_lane == lane else c["emergency_decel"]
        ceiling = min(ceiling, lane_end_acceleration(v, to_lane_end, threshold, c))
    return ceiling
