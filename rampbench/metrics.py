"""Episode metrics from traces, and their aggregation across episodes and seeds.

Definitions (``docs/metrics.md``):

* outcome: exactly one of ``success``, ``collision``, ``timeout``, ``off_road``;
* ``speed_impact_kmh`` (ΔV, counterfactual, the headline): for each completed lane
  change, the mean over the after-window samples — the moving vehicles of the target
  lane up to 100 m behind the ego, at each simulation step of the 5 s after the change
  completes — of their real speed minus their speed in the same traffic copied at the
  change's start without the ego (:mod:`rampbench.traffic.counterfactual`); a change
  with nobody behind scores 0 and is counted (``lane_changes_nobody_behind``); the
  episode's ΔV is the mean over its changes, NaN without one. Negative: the ego slowed
  the target lane;
* ``speed_impact_observed_kmh``: the first definition — the after-window's pooled mean
  speed minus the target lane's over the 2 s before the change starts (background
  traffic included). Parked vehicles are never counted; a lane that begins beside the
  ego (cut-out's deceleration lane) has nobody behind in it before the change, so its
  before window takes the after-window vehicles' own speeds over those 2 s;
* ``merge_speed_deficit_kmh``: the target lane's speed before the change (as above)
  minus the ego's when it completes;
* ``lane_changes``: completed lane changes (started when the commanded lane differs
  from the current one; completed when the ego is in the commanded lane within
  ``LANE_CHANGE_TOLERANCE_M`` of its centre line; aborted when the command changes first);
* ``mean_speed_kmh``, ``time_to_goal_s`` (NaN unless success), ``min_ttc_s`` (time to
  collision with the leader in the ego's lane, bumper to bumper, capped at
  ``TTC_CAP_S`` — no closing leader counts as the cap), ``max_abs_jerk`` [m/s^3];
  diagnostics ``end_x_m`` and ``end_lane_id``: where the episode ended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OUTCOMES = ("success", "collision", "timeout", "off_road")
LANE_CHANGE_TOLERANCE_M = 0.5
SPEED_IMPACT_BEHIND_M = 100.0
SPEED_IMPACT_BEFORE_S = 2.0
SPEED_IMPACT_AFTER_S = 5.0
LANE_WIDE_M = 200.0  # the lane-wide ΔV's reach, ahead and behind the ego
TTC_CAP_S = 20.0
VEHICLE_LENGTH_M = 5.0
KMH = 3.6


@dataclass(frozen=True)
class LaneChange:
    """Indices into the ego trace: first step commanded, first step completed."""

    start: int
    end: int
    from_lane: int
    to_lane: int


def lane_change_events(
    lane_id: np.ndarray,
    target_lane_id: np.ndarray,
    lat_to_target: np.ndarray,
    tolerance: float = LANE_CHANGE_TOLERANCE_M,
) -> list[LaneChange]:
    """Completed lane changes in an ego trace (see the module docstring)."""
    events: list[LaneChange] = []
    start = None
    origin = goal = -1
    for i in range(len(lane_id)):
        lane, target = int(lane_id[i]), int(target_lane_id[i])
        if start is None:
            if target != lane:
                start, origin, goal = i, lane, target
            continue
        if target != goal:  # aborted, or re-targeted: a new change may start here
            start = None
            if target != lane:
                start, origin, goal = i, lane, target
            continue
        if lane == goal and abs(float(lat_to_target[i])) < tolerance:
            events.append(LaneChange(start, i, origin, goal))
            start = None
    return events


def _behind(
    t: np.ndarray,
    ego_x: np.ndarray,
    others: dict[str, np.ndarray],
    lane: int,
    window,
    span: tuple[float, float] = (0.0, SPEED_IMPACT_BEHIND_M),
) -> np.ndarray:
    """Indices of the rows of ``others`` in ``lane``, moving (not parked), behind the ego
    by more than ``span[0]`` and at most ``span[1]`` metres (negative: ahead of it), at
    the ego steps where ``window(t)`` holds."""
    steps = np.flatnonzero(window(t))
    if len(steps) == 0 or len(others["t"]) == 0:
        return np.zeros(0, dtype=int)
    ego_x_at = dict(zip(np.round(t[steps], 6), ego_x[steps], strict=True))
    ot = np.round(others["t"], 6)
    moving = others["static"] < 0.5 if "static" in others else np.ones(len(ot), bool)
    keep = np.flatnonzero(np.isin(ot, list(ego_x_at)) & (others["lane_id"] == lane) & moving)
    if len(keep) == 0:
        return keep
    behind = np.array([ego_x_at[v] for v in ot[keep]]) - others["x"][keep]
    return keep[(behind > span[0]) & (behind <= span[1])]


def _before_speed(
    ego: dict[str, np.ndarray], others: dict[str, np.ndarray], ev: LaneChange
) -> float:
    """The target lane's speed over the 2 s before a change [m/s]: its moving vehicles up
    to 100 m behind the ego, pooled over vehicles and steps. A lane that begins beside
    the ego (cut-out's deceleration lane) has nobody behind in it yet: then the speeds,
    over the same 2 s and wherever they were, of the vehicles that are behind the ego in
    it during the 5 s after the change. NaN when neither has anyone."""
    t, x = ego["t"], ego["x"]
    t_start, t_end = float(t[ev.start]), float(t[ev.end])
    rows = _behind(t, x, others, ev.to_lane, _before_window(t_start))
    if len(rows):
        return float(np.mean(others["speed"][rows]))
    after = _behind(t, x, others, ev.to_lane, _after_window(t_end))
    ids = np.unique(others["vid"][after])
    ot = others["t"]
    same = np.isin(others["vid"], ids) & (ot >= t_start - SPEED_IMPACT_BEFORE_S) & (ot < t_start)
    return float(np.mean(others["speed"][same])) if same.any() else math.nan


def _after_rows(ego: dict[str, np.ndarray], others: dict[str, np.ndarray], ev: LaneChange):
    t_end = float(ego["t"][ev.end])
    return _behind(ego["t"], ego["x"], others, ev.to_lane, _after_window(t_end))


def speed_impact_per_change(
    ego: dict[str, np.ndarray], others: dict[str, np.ndarray], events: list[LaneChange]
) -> list[float]:
    """Observed ΔV [km/h] of each lane change: after-window mean minus before-window
    mean (NaN where a window has nobody)."""
    out = []
    for ev in events:
        after = _after_rows(ego, others, ev)
        after_speed = float(np.mean(others["speed"][after])) if len(after) else math.nan
        out.append((after_speed - _before_speed(ego, others, ev)) * KMH)
    return out


def _before_window(t_start: float):
    """The 2 s before a change's start."""
    return lambda tt: (tt >= t_start - SPEED_IMPACT_BEFORE_S) & (tt < t_start)


def _after_window(t_end: float):
    """The 5 s after a change's end."""
    return lambda tt: (tt > t_end) & (tt <= t_end + SPEED_IMPACT_AFTER_S)


def lane_wide_impact_per_change(
    ego: dict[str, np.ndarray], others: dict[str, np.ndarray], events: list[LaneChange]
) -> list[float]:
    """Lane-wide ΔV [km/h] of each lane change, the plainest reading of the paper's
    "change in speed on the target lane": the mean speed of the target lane's moving
    vehicles within ±200 m of the ego over the 5 s after the change minus that over
    the 2 s before it (NaN where a window has nobody)."""
    t, x = ego["t"], ego["x"]
    span = (-LANE_WIDE_M, LANE_WIDE_M)
    out = []
    for ev in events:
        t_start, t_end = float(t[ev.start]), float(t[ev.end])
        before = _behind(t, x, others, ev.to_lane, _before_window(t_start), span)
        after = _behind(t, x, others, ev.to_lane, _after_window(t_end), span)
        if len(before) and len(after):
            speeds = others["speed"]
            out.append((float(np.mean(speeds[after])) - float(np.mean(speeds[before]))) * KMH)
        else:
            out.append(math.nan)
    return out


def counterfactual_impact_per_change(
    ego: dict[str, np.ndarray],
    others: dict[str, np.ndarray],
    counterfactual: dict[str, np.ndarray] | None,
    events: list[LaneChange],
) -> list[tuple[float, bool]]:
    """(counterfactual ΔV [km/h], nobody behind) of each lane change: the mean over the
    after-window samples (moving target-lane vehicles up to 100 m behind the ego, the 5 s
    after the change completes) of real minus counterfactual speed of the same vehicle at
    the same time. Nobody behind scores 0 (and says so); NaN without a counterfactual."""
    out: list[tuple[float, bool]] = []
    for ev in events:
        t0 = round(float(ego["t"][ev.start]), 6)
        if counterfactual is None:
            out.append((math.nan, False))
            continue
        mine = np.round(counterfactual["t0"], 6) == t0
        if not mine.any():
            out.append((math.nan, False))
            continue
        cf = {(round(float(a), 6), int(v)): s for a, v, s in zip(
            counterfactual["t"][mine], counterfactual["vid"][mine],
            counterfactual["speed"][mine], strict=True)}  # fmt: skip
        rows = _after_rows(ego, others, ev)
        diffs = []
        for r in rows:
            key = (round(float(others["t"][r]), 6), int(others["vid"][r]))
            if key in cf:  # a vehicle the ego's presence brought in has no counterpart
                diffs.append(float(others["speed"][r]) - float(cf[key]))
        out.append((float(np.mean(diffs)) * KMH, False) if diffs else (0.0, True))
    return out


def merge_speed_deficit_per_change(
    ego: dict[str, np.ndarray], others: dict[str, np.ndarray], events: list[LaneChange]
) -> list[float]:
    """Target-lane speed before each change minus the ego's speed when it completes
    [km/h] (NaN where the lane had nobody): what drives ΔV."""
    return [(_before_speed(ego, others, ev) - float(ego["speed"][ev.end])) * KMH for ev in events]


def min_ttc(
    speed: np.ndarray, lead_gap: np.ndarray, lead_speed: np.ndarray, cap: float = TTC_CAP_S
) -> float:
    """Smallest time to collision with the leader; lead_gap is centre to centre."""
    gap = np.asarray(lead_gap, dtype=float) - VEHICLE_LENGTH_M
    closing = np.asarray(speed, dtype=float) - np.asarray(lead_speed, dtype=float)
    valid = np.isfinite(gap) & np.isfinite(closing) & (closing > 1e-6)
    if not valid.any():
        return cap
    ttc = np.maximum(gap[valid], 0.0) / closing[valid]
    return float(min(cap, ttc.min()))


def max_abs_jerk(t: np.ndarray, accel: np.ndarray) -> float:
    """Largest |da/dt| between consecutive samples [m/s^3]."""
    if len(t) < 2:
        return 0.0
    return float(np.max(np.abs(np.diff(accel) / np.diff(t))))


def _mean(values) -> float:
    kept = [v for v in values if not math.isnan(v)]
    return float(np.mean(kept)) if kept else math.nan


def episode_metrics(
    ego: dict[str, np.ndarray],
    others: dict[str, np.ndarray],
    outcome: str,
    counterfactual: dict[str, np.ndarray] | None = None,
) -> dict[str, float]:
    """All per-episode metrics of one finished episode (``counterfactual``: the trace's
    traffic without the ego; without it the counterfactual ΔV is NaN)."""
    if outcome not in OUTCOMES:
        raise ValueError(f"unknown outcome {outcome!r}")
    events = lane_change_events(ego["lane_id"], ego["target_lane_id"], ego["lat_to_target"])
    observed = speed_impact_per_change(ego, others, events)
    cf = counterfactual_impact_per_change(ego, others, counterfactual, events)
    scored = [v for v, _ in cf if not math.isnan(v)]
    duration = float(ego["t"][-1] - ego["t"][0]) if len(ego["t"]) else 0.0
    row: dict[str, float] = {name: float(outcome == name) for name in OUTCOMES}
    row.update(
        {
            "speed_impact_kmh": float(np.mean(scored)) if scored else math.nan,
            "speed_impact_observed_kmh": _mean(observed),
            "speed_impact_lane_kmh": _mean(lane_wide_impact_per_change(ego, others, events)),
            "merge_speed_deficit_kmh": _mean(merge_speed_deficit_per_change(ego, others, events)),
            "lane_changes": float(len(events)),
            "lane_changes_with_dv": float(len(scored)),
            "lane_changes_nobody_behind": float(sum(nobody for _, nobody in cf)),
            "lane_changes_with_observed_dv": float(sum(not math.isnan(v) for v in observed)),
            "mean_speed_kmh": float(np.mean(ego["speed"]) * KMH) if len(ego["speed"]) else 0.0,
            "time_to_goal_s": float(ego["t"][-1]) if outcome == "success" else math.nan,
            "duration_s": duration,
            "min_ttc_s": min_ttc(ego["speed"], ego["lead_gap"], ego["lead_speed"]),
            "max_abs_jerk": max_abs_jerk(ego["t"], ego["accel"]),
            # where the episode ended: locates collisions and missed merges
            "end_x_m": float(ego["x"][-1]) if len(ego["x"]) else math.nan,
            "end_lane_id": float(ego["lane_id"][-1]) if len(ego["lane_id"]) else math.nan,
        }
    )
    return row


# -- aggregation ---------------------------------------------------------------------
def nanmean(values) -> float:
    arr = np.asarray(list(values), dtype=float)
    arr = arr[~np.isnan(arr)]
    return float(arr.mean()) if len(arr) else math.nan


def summarize(rows: list[dict[str, float]]) -> dict[str, float]:
    """One run's aggregate: outcome rates in %, means of the rest (NaN-excluding)."""
    n = len(rows)
    if n == 0:
        raise ValueError("no episodes to summarize")
    out: dict[str, float] = {"episodes": float(n)}
    for name in OUTCOMES:
        out[f"{name}_rate"] = 100.0 * sum(r[name] for r in rows) / n
    for key in (
        "speed_impact_kmh", "speed_impact_observed_kmh", "speed_impact_lane_kmh",
        "merge_speed_deficit_kmh",
        "mean_speed_kmh", "time_to_goal_s", "min_ttc_s", "max_abs_jerk", "reward",
    ):  # fmt: skip
        if any(key in r for r in rows):
            out[key] = nanmean(r.get(key, math.nan) for r in rows)
    out["lane_changes_per_episode"] = nanmean(r["lane_changes"] for r in rows)
    # the counts behind every ΔV: nothing is dropped silently
    out["episodes_with_dv"] = float(sum(not math.isnan(r["speed_impact_kmh"]) for r in rows))
    out["episodes_with_observed_dv"] = float(
        sum(not math.isnan(r.get("speed_impact_observed_kmh", math.nan)) for r in rows)
    )
    out["episodes_without_lane_change"] = float(sum(r["lane_changes"] == 0 for r in rows))
    for key in ("lane_changes_with_dv", "lane_changes_nobody_behind"):
        out[key] = float(sum(r.get(key, 0.0) for r in rows))
    out.update(safety_summary(rows))
    return out


def safety_summary(rows: list[dict[str, float]]) -> dict[str, float]:
    """What the lane changes cost in safety (eq. 7's unsafe starts: % of the changes
    started and % of the episodes with one; the mean over episodes of the shortest true
    gap a change started into) and the range of a continuous level's output; NaN for
    evaluations made before the rows recorded them."""
    out = dict.fromkeys(("unsafe_start_pct", "unsafe_episode_pct", "min_start_gap_m",
                         "actor_min", "actor_max"), math.nan)  # fmt: skip
    recorded = [r for r in rows if "lane_change_starts" in r]
    if recorded:
        starts = sum(float(r["lane_change_starts"]) for r in recorded)
        unsafe = sum(float(r["unsafe_starts"]) for r in recorded)
        out["unsafe_start_pct"] = 100.0 * unsafe / starts if starts else math.nan
        out["unsafe_episode_pct"] = (
            100.0 * sum(float(r["unsafe_starts"]) > 0 for r in recorded) / len(recorded)
        )
        out["min_start_gap_m"] = nanmean(r["min_start_gap_m"] for r in recorded)
        lows = [float(r["actor_min"]) for r in recorded if not math.isnan(float(r["actor_min"]))]
        highs = [float(r["actor_max"]) for r in recorded if not math.isnan(float(r["actor_max"]))]
        if lows:
            out["actor_min"], out["actor_max"] = min(lows), max(highs)
    return out


PINNED = 0.99  # an actor output beyond this (in [-1, 1]) is at its bound


def actor_pinned(low: float, high: float) -> bool:
    """Whether a continuous level sat at one bound for a whole evaluation."""
    return not math.isnan(low) and (high <= -PINNED or low >= PINNED)


def _finite(values) -> np.ndarray:
    return np.asarray([v for v in values if not math.isnan(v)], dtype=float)


def bootstrap_ci(
    values, level: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean, ``scipy.stats.bootstrap`` (fixed seed: tables
    regenerate identically)."""
    from scipy.stats import bootstrap

    arr = _finite(values)
    if len(arr) == 0:
        return math.nan, math.nan
    if np.ptp(arr) == 0:  # one value, or all alike: every resample's mean is that value
        return float(arr[0]), float(arr[0])
    result = bootstrap((arr,), np.mean, confidence_level=level, n_resamples=resamples,
                       method="percentile", rng=np.random.default_rng(seed))  # fmt: skip
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def proportion_ci(successes: float, n: float, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a rate, in % (``scipy.stats.binomtest``; for one run's
    outcome rates). ``successes`` is rounded to a count (a rate times n)."""
    if n <= 0:
        return math.nan, math.nan
    from scipy.stats import binomtest

    k, trials = int(round(successes)), int(round(n))
    ci = binomtest(k, trials).proportion_ci(confidence_level=level, method="wilson")
    # exact at 0 and n successes (rounding would put the bound just inside (0, 100))
    lo = 0.0 if k <= 0 else max(0.0, 100.0 * float(ci.low))
    hi = 100.0 if k >= trials else min(100.0, 100.0 * float(ci.high))
    return lo, hi


def iqm(values) -> float:
    """Interquartile mean, rliable's: ``scipy.stats.trim_mean`` cutting 25 % each side."""
    from scipy.stats import trim_mean

    arr = _finite(values)
    return float(trim_mean(arr, 0.25)) if len(arr) else math.nan


def probability_of_improvement(x, y) -> float:
    """P(X > Y) + 0.5 P(X = Y) over all pairs: the Mann-Whitney U of X over Y / (n m)
    (``scipy.stats.mannwhitneyu``, as rliable computes it)."""
    from scipy.stats import mannwhitneyu

    a, b = _finite(x), _finite(y)
    if len(a) == 0 or len(b) == 0:
        return math.nan
    return float(mannwhitneyu(a, b, alternative="greater").statistic / (len(a) * len(b)))
