"""Rule-based reference (ours, not in the paper): IDM car-following plus gap acceptance
with a mandatory lane change toward the goal lane, through the shared planner and PID.

It sees what every method sees (the Kalman-filtered V2V view in the observation) and
speaks the ``command`` action mode: [lane change flag, lookahead, target speed].

* Longitudinal: IDM (highway-env's constants) behind the leader in the ego's lane, and
  behind the leader of the target lane while changing; a dead end (the end of the
  acceleration lane) is a stationary leader.
* Lateral: change one lane toward the goal when the lead and lag gaps in the target lane
  exceed time headways and neither the ego nor the new follower must brake harder than
  ``b_safe`` to stop closing in (MOBIL's safety criterion, computed kinematically: the
  IDM-based form rejects nearly every gap near capacity flow, where IDM's desired gap
  is ~40 m at 20 m/s). Before and while a gap is missing, the driver tracks
  the nearest safe insertion point of a target-lane gap (a PD law on position and speed
  error); a dead end is met with a late, firm stop. Every threshold is ours, chosen to
  make a careful driver.
"""

from __future__ import annotations

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from rampbench.agents.base import EGO, Method
from rampbench.agents.common import lane_neighbours

FAR = 400.0


class RuleBasedMethod(Method):
    """IDM + gap acceptance with a mandatory lane change toward the goal."""

    name = "rule-based"
    description = "IDM car-following + gap acceptance, mandatory lane change (reference)"
    action_mode = "command"

    @classmethod
    def default_config(cls) -> dict:
        return {
            "a_max": IDMVehicle.COMFORT_ACC_MAX,
            "b_comfort": -IDMVehicle.COMFORT_ACC_MIN,
            "distance_wanted": IDMVehicle.DISTANCE_WANTED,  # centre to centre [m]
            "time_wanted": IDMVehicle.TIME_WANTED,
            "delta": IDMVehicle.DELTA,
            "b_safe": 2.0,  # [m/s^2] most braking a lane change may impose on anyone
            "b_safe_waiting": 4.0,  # ... when stopped at the end of the lane
            "ego_accel": 1.5,  # [m/s^2] what the ego is assumed to accelerate at, merging
            "safety_margin_m": 5.0,  # bumper gap left when speeds have matched
            "command_horizon_s": 0.4,  # target speed = v + a * horizon (P-loop lag)
            "min_gap_m": 6.0,  # bumper to bumper, lead and lag
            "lead_headway_s": 0.6,
            "lag_headway_s": 0.8,
            "gap_search_m": 80.0,  # start tracking a gap this far before the zone
            "seek_accel": 2.0,  # [m/s^2] bound of the gap-tracking law
            "seek_kp": 0.25,  # [1/s^2] position error gain
            "seek_kv": 0.8,  # [1/s] speed error gain
            "stop_margin_m": 8.0,  # stop this far before a dead end
            "end_clearance_s": 1.0,  # start a change only with this much time to the end
            "stop_decel": 2.0,  # start braking for a dead end when this is needed
            "lookahead_s": 1.8,
            "min_lookahead_m": 10.0,
            "vehicle_length": 5.0,
        }

    # -- IDM ------------------------------------------------------------------------
    def idm(self, v: float, v0: float, gap: float | None, v_lead: float) -> float:
        """IDM acceleration; ``gap`` is centre to centre, None for a free road."""
        c = self.config
        a = c["a_max"] * (1.0 - (max(v, 0.0) / max(v0, 0.1)) ** c["delta"])
        if gap is not None:
            s_star = (
                c["distance_wanted"]
                + v * c["time_wanted"]
                + v * (v - v_lead) / (2.0 * np.sqrt(c["a_max"] * c["b_comfort"]))
            )
            a -= c["a_max"] * (s_star / max(gap, 0.1)) ** 2
        return float(a)

    @staticmethod
    def neighbours(obs: dict, lane: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(leader row, follower row) in a lane, from the sensed vehicles."""
        return lane_neighbours(obs, lane)

    def _follow(self, v: float, v0: float, lead: np.ndarray | None, dead_end: float) -> float:
        """IDM behind a leader, plus a late, firm stop before a dead end (IDM would treat
        the end of the acceleration lane as a wall 100 m early and crawl to it)."""
        if lead is not None:
            a = self.idm(v, v0, float(lead[0]), float(np.hypot(lead[2], lead[3])))
        else:
            a = self.idm(v, v0, None, 0.0)
        if dead_end < FAR:
            room = max(dead_end - self.config["stop_margin_m"], 0.1)
            a_stop = -(v * v) / (2.0 * room)
            if a_stop < -self.config["stop_decel"] or room < 1.0:
                a = min(a, a_stop)
        return float(a)

    # -- decision -------------------------------------------------------------------
    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        c = self.config
        ego = obs["ego"]
        v = float(ego[EGO["speed"]])
        v0 = float(ego[EGO["speed_limit"]])
        lane = int(round(float(ego[EGO["lane_id"]])))
        commanded = int(round(float(ego[EGO["target_lane_id"]])))
        dead_end = float(ego[EGO["to_dead_end"]])
        lead, _ = self.neighbours(obs, lane)
        accel = self._follow(v, v0, lead, dead_end)
        change = False
        if commanded != lane:
            # Finish a change once started: follow both leaders; the lane end no longer
            # holds the ego back (it is leaving that lane), unless it is about to hit it.
            t_lead, _ = self.neighbours(obs, commanded)
            accel = min(self._follow(v, v0, lead, FAR), self._follow(v, v0, t_lead, FAR))
            change = True
        elif ego[EGO["lanes_to_goal"]] > 0:
            target = lane + int(ego[EGO["goal_direction"]])
            t_lead, t_lag = self.neighbours(obs, target)
            # Close to a dead end, only start a change slowly enough to clear its end.
            room = dead_end - c["stop_margin_m"]
            clear = dead_end >= FAR or room >= v * c["end_clearance_s"] or v < 2.0
            # Waiting at the lane end, accept MOBIL's usual b_safe (4 m/s^2), not ours.
            waiting = dead_end < FAR and v < 2.0 and room < 10.0
            b_safe = c["b_safe_waiting"] if waiting else c["b_safe"]
            if (
                ego[EGO["can_change"]] > 0.5
                and clear
                and self.gap_verdict(v, v0, t_lead, t_lag, b_safe)
            ):
                change = True
                accel = min(self._follow(v, v0, lead, FAR), self._follow(v, v0, t_lead, FAR))
            elif ego[EGO["to_zone_start"]] < c["gap_search_m"]:
                accel = min(accel, self.gap_tracking(obs, target, v))
        lookahead = max(c["min_lookahead_m"], c["lookahead_s"] * v)
        if change and dead_end < FAR:
            lookahead = min(lookahead, max(6.0, dead_end - 2.0))  # steer out before the end
        target_speed = float(np.clip(v + accel * c["command_horizon_s"], 0.0, v0))
        return np.array([1.0 if change else 0.0, lookahead, target_speed], dtype=np.float32)

    def gap_verdict(
        self,
        v: float,
        v0: float,
        lead: np.ndarray | None,
        lag: np.ndarray | None,
        b_safe: float,
    ) -> bool:
        """Accept a gap: bumper gaps above a time headway to the new leader and from the
        new follower, and neither the ego nor the new follower needing to brake harder
        than ``b_safe`` to avoid closing in (MOBIL's safety criterion, kinematically)."""
        c = self.config
        length = c["vehicle_length"]
        if lead is not None:
            v_lead = float(np.hypot(lead[2], lead[3]))
            bumper = float(lead[0]) - length
            if bumper < max(c["min_gap_m"], c["lead_headway_s"] * v):
                return False
            if self.required_braking(v, v_lead, bumper, 0.0) > b_safe:
                return False
        if lag is not None:
            v_lag = float(np.hypot(lag[2], lag[3]))
            bumper = -float(lag[0]) - length
            if bumper < max(c["min_gap_m"], c["lag_headway_s"] * v_lag):
                return False
            if self.required_braking(v_lag, v, bumper, c["ego_accel"]) > b_safe:
                return False
        return True

    def required_braking(
        self, v_rear: float, v_front: float, bumper: float, front_accel: float
    ) -> float:
        """Constant braking the rear vehicle needs to match the front one's speed (which
        accelerates at ``front_accel``) before the gap shrinks below ``safety_margin_m``."""
        closing = v_rear - v_front
        if closing <= 0.0:
            return 0.0
        room = max(bumper - self.config["safety_margin_m"], 0.1)
        return closing * closing / (2.0 * room) - front_accel

    def gap_tracking(self, obs: dict, target: int, v: float) -> float:
        """Acceleration toward the nearest safe insertion point of a target-lane gap.

        For each gap between consecutive target-lane vehicles, the safe window runs from
        a headway behind its leader to a headway ahead of its follower; the ego aims at
        the window point nearest to it and at the gap's speed (a PD law on position and
        speed error). No gap in sight: no constraint.
        """
        c = self.config
        rows = obs["vehicles"][obs["mask"] > 0.5]
        rows = rows[np.round(rows[:, 6]).astype(int) == target]
        if len(rows) == 0:
            return np.inf
        order = np.argsort(rows[:, 0])
        px = rows[order, 0].astype(float)
        speeds = np.hypot(rows[order, 2], rows[order, 3]).astype(float)
        length = c["vehicle_length"]
        best = None
        for k in range(len(px) + 1):
            lag_x = px[k - 1] if k > 0 else -np.inf
            lead_x = px[k] if k < len(px) else np.inf
            v_lag = speeds[k - 1] if k > 0 else None
            v_lead = speeds[k] if k < len(px) else None
            v_gap = np.mean([s for s in (v_lag, v_lead) if s is not None])
            lo = lag_x + length + max(c["min_gap_m"], c["lag_headway_s"] * v_gap) + 3.0
            hi = lead_x - length - max(c["min_gap_m"], c["lead_headway_s"] * v_gap) - 3.0
            if lo > hi:
                continue
            aim = min(max(0.0, lo), hi)
            if best is None or abs(aim) < abs(best[0]):
                best = (aim, v_gap)
        if best is None:
            return -c["seek_accel"]  # no gap at all in sight: slow down and wait for one
        aim, v_gap = best
        a = c["seek_kp"] * aim + c["seek_kv"] * (v_gap - v)
        return float(np.clip(a, -c["seek_accel"], c["seek_accel"]))
