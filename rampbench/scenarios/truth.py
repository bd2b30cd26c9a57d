"""The simulated world as it is (not as the ego senses it): the truth frame the V2V
messages are made from, the trace's rows of the other vehicles, and the true gaps a lane
change starts into (for diagnostics)."""

from __future__ import annotations

import numpy as np

from rampbench.sensing import N_STATE, TruthFrame


def truth_frame(road, ego, lane_ids: dict, time: float) -> TruthFrame:
    """Every other vehicle's state ``[x, y, vx, vy, ax, ay, lane_id]``, id and target lane
    (from the compiled core's arrays when it runs the traffic)."""
    if road.core is not None:
        arrays = road.core.truth(road, ego, lane_ids)
        if arrays is not None:
            return TruthFrame(time, *arrays)
    others = [v for v in road.vehicles if v is not ego]
    n = len(others)
    states = np.zeros((n, N_STATE))
    target = np.zeros(n)
    ids = np.zeros(n, dtype=int)
    for i, v in enumerate(others):
        c, s = np.cos(v.heading), np.sin(v.heading)
        a = v.action.get("acceleration", 0.0) if isinstance(v.action, dict) else 0.0
        lane_id = lane_ids.get(v.lane_index, -1)
        states[i] = (v.position[0], v.position[1], v.speed * c, v.speed * s, a * c, a * s, lane_id)
        tl = getattr(v, "target_lane_index", None)
        target[i] = lane_ids.get(tl, lane_id) if tl is not None else lane_id
        ids[i] = v.vid
    return TruthFrame(time, ids, states, target)


def lead_and_offset(road, ego) -> tuple[float, float, float]:
    """The trace's (lateral offset of ``ego`` to its target lane's centre, gap to the
    leader in its lane, the leader's speed; NaN without one), from the compiled core's
    arrays when it runs the traffic."""
    if road.core is not None:
        found = road.core.lead_and_offset(road, ego)
        if found is not None:
            return found
    _, lat = road.network.get_lane(ego.target_lane_index).local_coordinates(ego.position)
    front, _ = road.neighbour_vehicles(ego, ego.lane_index)
    if front is None:
        return float(lat), np.nan, np.nan
    return float(lat), float(ego.lane_distance_to(front)), float(front.speed)


def others_rows(frame: TruthFrame, static_ids: list[int]) -> np.ndarray:
    """The trace's rows of the other vehicles (trace.OTHER_COLUMNS without t)."""
    states = frame.states
    rows = np.empty((len(frame.ids), 6))
    rows[:, 0] = frame.ids
    rows[:, 1:3] = states[:, 0:2]
    rows[:, 3] = states[:, 6]
    rows[:, 4] = np.hypot(states[:, 2], states[:, 3])
    rows[:, 5] = np.isin(frame.ids, static_ids) if static_ids else 0.0
    return rows


def target_lane_gaps(road, ego, time: float) -> dict:
    """The true bumper-to-bumper gaps and closing speeds to the leader and the follower
    in the ego's target lane (NaN when there is none), for diagnostics: what a lane
    change started into, whatever the ego sensed."""
    lane = road.network.get_lane(ego.target_lane_index)
    s_ego = lane.local_coordinates(ego.position)[0]
    front, rear = road.neighbour_vehicles(ego, ego.target_lane_index)
    event = {"time": time, "speed": float(ego.speed)}
    for name, other, sign in (("lead", front, 1.0), ("lag", rear, -1.0)):
        if other is None:
            event[f"{name}_gap"] = event[f"{name}_closing"] = float("nan")
            continue
        ds = sign * (lane.local_coordinates(other.position)[0] - s_ego)
        event[f"{name}_gap"] = float(ds - (ego.LENGTH + other.LENGTH) / 2)
        event[f"{name}_closing"] = float(sign * (ego.speed - other.speed))
    return event
