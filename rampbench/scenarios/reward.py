"""Eq. 7 of the paper: the reward of one decision, from the events of its simulation steps.

    R = R_LC_success + R_LC_fail + R_goal_success + R_goal_fail + R_collision
        + R_efficiency + R_speed_impact                                         (7)

The paper gives the terms and that "a higher penalty weight was assigned to rewards
related to reaching the destination and maintaining average traffic speed", not the
weights: they are ours (:func:`default_config`), one setting for every method.

Versions (``version``):

* ``v3`` (default): ``v2``, and a lane change started unsafely is a failed lane change
  (R_LC_fail, ``lc_unsafe`` = -0.5, cancelling its completion's +0.5): unsafe when the
  true target-lane leader or follower is under ``lc_safe_gap_m`` bumper to bumper, or
  closing on the ego with a time to collision under ``lc_safe_ttc_s``. Under ``v2`` a
  change into a 3-5 m gap cost nothing when the car following saved it (a quarter of
  PER-HRL's changes, ``rampbench diagnose``); ``v3`` prices it for every method alike,
  a price, not a shield: an unsafe change that reaches the goal still beats a timeout;
* ``v2``: a collision also fails the goal (the ego never reaches its
  destination), so a crash costs -2.5 against a timeout's -1.0; the speed-impact term
  charges only the ego's follower — the nearest vehicle up to 100 m behind it in its
  lane — for the speed it loses during the decision (0.1 per m/s), at most
  ``speed_impact_cap`` over an episode, so that it can never turn a success into a
  failure's return or make a crash look cheap;
* ``v1``: the first weights — a collision -1.5 alone (barely worse than a timeout), and
  the speed-impact term on the mean speed change of every vehicle up to 100 m behind in
  the ego's lane, every decision, unbounded (variant ``reward-v1``).

``v2`` stays selectable as variant ``reward-v2``, so the change is measured.
"""

from __future__ import annotations

import math

REWARD_COMPONENTS = (
    "lc_success", "lc_fail", "goal_success", "goal_fail", "collision", "efficiency",
    "speed_impact",
)  # fmt: skip
REWARD_EVENTS = (*REWARD_COMPONENTS, "lc_unsafe")  # what a decision counts; v3 prices all
REWARD_VERSIONS = ("v1", "v2", "v3")


def default_config() -> dict:
    return {
        "version": "v3",
        "lc_success": 0.5,  # per completed lane change toward the goal
        "lc_fail": -0.2,  # per aborted one
        "lc_unsafe": -0.5,  # v3: per one started into an unsafe gap (also R_LC_fail)
        "lc_safe_gap_m": 5.0,  # v3: the shortest safe gap, bumper to bumper
        "lc_safe_ttc_s": 2.0,  # v3: the shortest safe time to collision, when closing
        "goal_success": 1.0,
        "goal_fail": -1.0,  # timeout, off-road and (v2, v3) collision
        "collision": -1.5,
        "efficiency": 0.5,  # times the share of the time limit left at success
        "speed_impact": 0.1,  # per m/s of speed lost behind the ego
        "speed_impact_cap": 0.5,  # v2, v3: the most the term may cost in one episode
    }


class EpisodeReward:
    """Weights one decision's events into eq. 7's parts, keeping the episode's running
    speed-impact charge for the v2 cap."""

    def __init__(self, config: dict) -> None:
        if config["version"] not in REWARD_VERSIONS:
            raise ValueError(
                f"unknown reward version {config['version']!r}; choose from "
                f"{', '.join(REWARD_VERSIONS)}"
            )
        self.config = config
        self.speed_impact_charged = 0.0

    @property
    def follower_only(self) -> bool:
        """Whether the speed-impact term watches the ego's follower alone (v2)."""
        return self.config["version"] in ("v2", "v3")

    def is_unsafe_start(self, gaps: dict) -> bool:
        """Whether a lane change starting into ``gaps`` (:func:`target_lane_gaps`: the true
        bumper gaps and closing speeds to the target-lane leader and follower) is unsafe:
        a gap under ``lc_safe_gap_m``, or a closing one under ``lc_safe_ttc_s`` to go."""
        w = self.config
        for name in ("lead", "lag"):
            gap, closing = gaps[f"{name}_gap"], gaps[f"{name}_closing"]
            if math.isnan(gap):
                continue
            if gap < w["lc_safe_gap_m"]:
                return True
            if closing > 0.0 and gap / closing < w["lc_safe_ttc_s"]:
                return True
        return False

    def parts(self, events: dict[str, float], outcome: str | None, time_share: float) -> dict:
        """Eq. 7's weighted parts of one decision. ``events``: counts of lane changes and
        the (non-positive) speed change behind the ego [m/s] (and, for ``v3``,
        ``lc_unsafe``: unsafe starts, charged in R_LC_fail); ``time_share``: the share of
        the time limit used so far."""
        w = self.config
        ev = dict(events)
        if outcome == "success":
            ev["goal_success"] = 1.0
            ev["efficiency"] = 1.0 - time_share
        elif outcome == "collision":
            ev["collision"] = 1.0
            if w["version"] != "v1":
                ev["goal_fail"] = 1.0
        elif outcome in ("timeout", "off_road"):
            ev["goal_fail"] = 1.0
        out = {k: float(w[k] * ev.get(k, 0.0)) for k in REWARD_COMPONENTS}
        if w["version"] == "v3":
            out["lc_fail"] += float(w["lc_unsafe"] * ev.get("lc_unsafe", 0.0))
        if w["version"] != "v1":
            room = max(0.0, w["speed_impact_cap"] - self.speed_impact_charged)
            out["speed_impact"] = max(out["speed_impact"], -room)
            self.speed_impact_charged -= out["speed_impact"]
        return out
