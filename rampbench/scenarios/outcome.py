"""The episode's outcome at one simulation step: exactly one of ``success``,
``collision``, ``off_road``, ``timeout`` (or None while it runs)."""

from __future__ import annotations

from rampbench.road.geometry import Layout


def check_outcome(
    ego, layout: Layout, time: float, duration: float, merged_x: float | None
) -> tuple[str | None, str, float | None]:
    """(outcome, reason, merged_x): ``merged_x`` is where a cut-in ego first reached a
    goal lane (None until then; success needs it and the goal x)."""
    if ego.crashed:
        return "collision", "", merged_x
    lane = ego.lane
    s, lat = lane.local_coordinates(ego.position)
    if abs(lat) > lane.width_at(s) / 2 + 1.5 or s > lane.length + 10.0:
        return "off_road", "", merged_x
    lane_id = layout.lane_ids[ego.lane_index]
    if layout.scenario == "cut-in":
        if lane_id in layout.goal_lanes and merged_x is None:
            merged_x = float(ego.position[0])  # merged mid lane change
        if merged_x is not None and ego.position[0] >= layout.goal_x:
            return "success", "", merged_x
    else:
        if ego.lane_index in layout.exit_lanes:
            along = s + (0.0 if ego.lane_index == layout.exit_lanes[0] else lane.length)
            if ego.lane_index != layout.exit_lanes[0] or along >= layout.exit_success_s:
                return "success", "", merged_x
        elif ego.position[0] > layout.zone[1] + 5.0:
            return "timeout", "missed_exit", merged_x
    if time >= duration - 1e-9:
        return "timeout", "time_limit", merged_x
    return None, "", merged_x
