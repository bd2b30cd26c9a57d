"""Metric definitions on constructed traces whose answers are worked out by hand."""

import math

import numpy as np
import pytest

from rampbench import metrics as m


def _ego(t, x, lane, target, lat, speed=None, accel=None, gap=None, lead_speed=None):
    n = len(t)
    return {
        "t": np.asarray(t, float),
        "x": np.asarray(x, float),
        "y": np.zeros(n),
        "speed": np.asarray(speed if speed is not None else np.full(n, 20.0), float),
        "accel": np.asarray(accel if accel is not None else np.zeros(n), float),
        "heading": np.zeros(n),
        "lane_id": np.asarray(lane, float),
        "target_lane_id": np.asarray(target, float),
        "lat_to_target": np.asarray(lat, float),
        "lead_gap": np.asarray(gap if gap is not None else np.full(n, np.nan), float),
        "lead_speed": np.asarray(lead_speed if lead_speed is not None else np.full(n, np.nan)),
    }


def _merge_trace():
    """Ego at 10 m/s, 0.5 s steps; lane change 2 -> 1 commanded at t=2, done at t=3."""
    t = np.arange(0, 10.01, 0.5)
    x = 10.0 * t
    lane = np.where(t < 2.75, 2, 1)
    target = np.where(t < 2.0, 2, 1)
    lat = np.where(t < 2.0, 0.0, np.where(t < 3.0, 2.0, 0.2))
    ego = _ego(t, x, lane, target, lat)
    rows = []
    for ti, xi in zip(t, x, strict=True):
        # A: lane 1, 30 m behind; 20 m/s before the change starts, 16 m/s after it ends.
        rows.append((ti, 1, xi - 30.0, 0.0, 1, 20.0 if ti < 2.0 else 16.0))
        rows.append((ti, 2, xi + 10.0, 0.0, 1, 30.0))  # B: ahead of the ego: not counted
        rows.append((ti, 3, xi - 150.0, 0.0, 1, 5.0))  # C: beyond 100 m behind
        rows.append((ti, 4, xi - 20.0, 0.0, 0, 1.0))  # D: another lane
    arr = np.array(rows)
    others = {c: arr[:, i] for i, c in enumerate(("t", "vid", "x", "y", "lane_id", "speed"))}
    return ego, others


def test_lane_change_event_start_and_completion():
    ego, _ = _merge_trace()
    events = m.lane_change_events(ego["lane_id"], ego["target_lane_id"], ego["lat_to_target"])
    assert events == [m.LaneChange(start=4, end=6, from_lane=2, to_lane=1)]


def test_aborted_lane_change_is_not_counted():
    lane = [2, 2, 2, 2, 2]
    target = [2, 1, 1, 2, 2]
    events = m.lane_change_events(np.array(lane), np.array(target), np.zeros(5))
    assert events == []


def test_speed_impact_by_hand():
    ego, others = _merge_trace()
    events = m.lane_change_events(ego["lane_id"], ego["target_lane_id"], ego["lat_to_target"])
    # before: t in [0, 2): A at 20; after: t in (3, 8]: A at 16 -> -4 m/s = -14.4 km/h
    assert m.speed_impact_per_change(ego, others, events) == [pytest.approx(-14.4)]
    row = m.episode_metrics(ego, others, "success")
    assert row["speed_impact_observed_kmh"] == pytest.approx(-14.4)
    assert math.isnan(row["speed_impact_kmh"])  # no counterfactual traffic recorded
    assert row["lane_changes"] == 1
    # deficit: the lane's 20 m/s before minus the ego's recorded 20 m/s at completion
    assert row["merge_speed_deficit_kmh"] == pytest.approx(0.0)
    slow = dict(ego, speed=np.full(len(ego["t"]), 15.0))
    assert m.episode_metrics(slow, others, "success")["merge_speed_deficit_kmh"] == pytest.approx(
        18.0
    )


def _counterfactual(others, braking_kmh: float):
    """The same traffic without the ego: A keeps 20 m/s, that is, it braked by
    ``braking_kmh`` in reality only because of the ego's change (started at t=2)."""
    sel = others["t"] >= 2.0
    speed = np.where(others["vid"][sel] == 1, 20.0, others["speed"][sel])
    return {"t0": np.full(sel.sum(), 2.0), "t": others["t"][sel], "vid": others["vid"][sel],
            "x": others["x"][sel], "lane_id": others["lane_id"][sel], "speed": speed}  # fmt: skip


def test_counterfactual_speed_impact_equals_the_braking_it_caused():
    ego, others = _merge_trace()
    row = m.episode_metrics(ego, others, "success", _counterfactual(others, 14.4))
    assert row["speed_impact_kmh"] == pytest.approx(-14.4)  # real 16 vs 20 without the ego
    assert row["lane_changes_with_dv"] == 1 and row["lane_changes_nobody_behind"] == 0


def test_counterfactual_background_is_not_the_ego():
    """A vehicle that slows as much without the ego (background) scores 0."""
    ego, others = _merge_trace()
    cf = _counterfactual(others, 0.0)
    cf["speed"] = np.where(cf["vid"] == 1, np.where(cf["t"] < 2.0, 20.0, 16.0), cf["speed"])
    row = m.episode_metrics(ego, others, "success", cf)
    assert row["speed_impact_kmh"] == pytest.approx(0.0)
    assert row["speed_impact_observed_kmh"] == pytest.approx(-14.4)  # observed counts it


def test_counterfactual_nobody_behind_scores_zero_and_is_counted():
    ego, others = _merge_trace()
    ahead = {k: v[others["vid"] == 2] for k, v in others.items()}
    row = m.episode_metrics(ego, ahead, "success", _counterfactual(ahead, 0.0))
    assert row["speed_impact_kmh"] == 0.0 and row["lane_changes_nobody_behind"] == 1


def test_parked_vehicles_are_not_counted():
    ego, others = _merge_trace()
    parked = {k: v[others["vid"] == 1].copy() for k, v in others.items()}
    parked["vid"][:] = 9
    parked["speed"][:] = 0.0
    parked["x"] = np.interp(parked["t"], ego["t"], ego["x"]) - 40.0
    both = {k: np.concatenate([others[k], parked[k]]) for k in others}
    both["static"] = np.concatenate([np.zeros(len(others["t"])), np.ones(len(parked["t"]))])
    events = m.lane_change_events(ego["lane_id"], ego["target_lane_id"], ego["lat_to_target"])
    assert m.speed_impact_per_change(ego, both, events) == [pytest.approx(-14.4)]


def test_a_lane_that_begins_beside_the_ego_is_scored():
    """Nobody is behind the ego in the target lane before the change (the lane begins
    there): the before window takes the after-window vehicles' own earlier speeds."""
    ego, others = _merge_trace()
    late = others["lane_id"].copy()
    late[(others["vid"] == 1) & (others["t"] < 2.0)] = 2  # A joins lane 1 only later
    shifted = dict(others, lane_id=late)
    events = m.lane_change_events(ego["lane_id"], ego["target_lane_id"], ego["lat_to_target"])
    assert m.speed_impact_per_change(ego, shifted, events) == [pytest.approx(-14.4)]


def test_speed_impact_nan_without_lane_change_or_followers():
    ego, others = _merge_trace()
    no_change = dict(ego, target_lane_id=ego["lane_id"].copy())
    row = m.episode_metrics(no_change, others, "timeout", _counterfactual(others, 0.0))
    assert math.isnan(row["speed_impact_kmh"]) and math.isnan(row["speed_impact_observed_kmh"])
    empty = {k: v[others["vid"] == 2] for k, v in others.items()}  # only the vehicle ahead
    assert math.isnan(m.episode_metrics(ego, empty, "success")["speed_impact_observed_kmh"])


def test_min_ttc_and_jerk_by_hand():
    # bumper gap 25-5 = 20 m, closing 5 m/s -> 4 s; second step not closing.
    assert m.min_ttc(np.array([20.0, 20.0]), np.array([25.0, 45.0]), np.array([15.0, 20.0])) == 4.0
    assert m.min_ttc(np.array([20.0]), np.array([np.nan]), np.array([np.nan])) == m.TTC_CAP_S
    assert m.max_abs_jerk(np.array([0.0, 0.1, 0.2]), np.array([0.0, 1.0, -1.0])) == pytest.approx(
        20.0
    )


def test_outcome_flags_and_time_to_goal():
    ego, others = _merge_trace()
    row = m.episode_metrics(ego, others, "collision")
    assert [row[o] for o in m.OUTCOMES] == [0.0, 1.0, 0.0, 0.0]
    assert math.isnan(row["time_to_goal_s"])
    assert m.episode_metrics(ego, others, "success")["time_to_goal_s"] == 10.0
    assert row["mean_speed_kmh"] == pytest.approx(72.0)
    assert row["end_x_m"] == 100.0 and row["end_lane_id"] == 1
    with pytest.raises(ValueError):
        m.episode_metrics(ego, others, "crashed")


def test_aggregates():
    rows = [
        {"success": 1.0, "collision": 0.0, "timeout": 0.0, "off_road": 0.0,
         "speed_impact_kmh": -2.0, "lane_changes": 1.0, "mean_speed_kmh": 70.0},
        {"success": 0.0, "collision": 1.0, "timeout": 0.0, "off_road": 0.0,
         "speed_impact_kmh": math.nan, "lane_changes": 0.0, "mean_speed_kmh": 50.0},
    ]  # fmt: skip
    s = m.summarize(rows)
    assert s["success_rate"] == 50.0 and s["collision_rate"] == 50.0
    assert s["speed_impact_kmh"] == -2.0 and s["episodes_with_dv"] == 1
    assert s["episodes_without_lane_change"] == 1
    assert m.iqm(range(1, 9)) == 4.5
    assert m.probability_of_improvement([1, 2], [1]) == 0.75
    lo, hi = m.bootstrap_ci([1.0, 2.0, 3.0, 4.0])
    assert lo < 2.5 < hi and (lo, hi) == m.bootstrap_ci([1.0, 2.0, 3.0, 4.0])
    lo, hi = m.proportion_ci(50, 100)
    assert 40 < lo < 50 < hi < 60
    assert m.proportion_ci(0, 200)[0] == 0.0 and m.proportion_ci(200, 200)[1] == 100.0


def test_lane_wide_speed_impact_by_hand():
    """The target lane within ±200 m: A (30 m behind) 20 -> 16 m/s, B (10 m ahead) at
    30 m/s throughout; C (150 m behind) at 5 m/s now counts; D is in another lane.
    Before (t in [0, 2)): (20 + 30 + 5) / 3; after (t in (3, 8]): (16 + 30 + 5) / 3."""
    ego, others = _merge_trace()
    events = m.lane_change_events(ego["lane_id"], ego["target_lane_id"], ego["lat_to_target"])
    expected = ((16 + 30 + 5) / 3 - (20 + 30 + 5) / 3) * 3.6
    assert m.lane_wide_impact_per_change(ego, others, events) == [pytest.approx(expected)]
    row = m.episode_metrics(ego, others, "success")
    assert row["speed_impact_lane_kmh"] == pytest.approx(expected)
    far = dict(others, x=np.where(others["vid"] == 3, others["x"] - 100.0, others["x"]))
    without_c = ((16 + 30) / 2 - (20 + 30) / 2) * 3.6  # C now 250 m behind: out of reach
    assert m.lane_wide_impact_per_change(ego, far, events) == [pytest.approx(without_c)]


def test_statistics_give_the_textbook_answers():
    """The library calls behind the tables, on cases with known answers."""
    # Wilson score interval, 8 of 10 at 95 %: 0.4902 .. 0.9433 (Wilson 1927; Newcombe 1998)
    lo, hi = m.proportion_ci(8, 10)
    assert abs(lo - 49.02) < 0.01 and abs(hi - 94.33) < 0.01
    # IQM of 0..99: the mean of 25..74
    assert m.iqm(range(100)) == 49.5
    assert m.iqm([1.0, 100.0, 2.0, 3.0]) == 2.5  # the outer quarters cut
    # every pair of X above Y: 1; below: 0; all tied: 0.5
    assert m.probability_of_improvement([5, 6], [1, 2, 3]) == 1.0
    assert m.probability_of_improvement([1], [5, 6]) == 0.0
    assert m.probability_of_improvement([2, 2], [2]) == 0.5
    # percentile bootstrap of the mean: inside the data's range, narrower with more data
    wide = m.bootstrap_ci([0.0, 1.0] * 5)
    narrow = m.bootstrap_ci([0.0, 1.0] * 500)
    assert 0.0 < wide[0] < 0.5 < wide[1] < 1.0 and narrow[1] - narrow[0] < wide[1] - wide[0]
    assert abs((narrow[1] - narrow[0]) / 2 - 1.96 * 0.5 / 1000**0.5) < 0.005
    assert m.bootstrap_ci([7.0, 7.0]) == (7.0, 7.0)
