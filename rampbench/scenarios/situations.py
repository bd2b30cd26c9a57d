"""The scenes of the critical conditions (``scenarios.conditions``), set up around the ego
as it comes to the change zone (:data:`TRIGGER_BEFORE_ZONE_M`): seeded families
(positions, speeds and the other drivers' parameters drawn per episode), not replays.
Each places drivers who never yield (c = 0) in the lane the ego must enter, so that a
change at the first feasible moment meets them (the stream mixes in drivers who yield at
once, so that which driver yields decides the gap); ``docs/traffic.md`` says what each
tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _target_lane(env) -> int:
    """The lane id the ego's first change enters."""
    lay = env.layout
    return lay.lane_ids[env.vehicle.lane_index] + lay.goal_direction


def _clear(env, lane_id: int, x_lo: float, x_hi: float) -> None:
    """Remove the traffic of lane ``lane_id`` between ``x_lo`` and ``x_hi``."""
    road, lay, ego = env.road, env.layout, env.vehicle
    road.vehicles[:] = [
        v
        for v in road.vehicles
        if v is ego
        or lay.lane_ids.get(v.lane_index) != lane_id
        or not x_lo <= v.position[0] <= x_hi
        or v.speed == 0.0  # parked
    ]


def _spawn(env, lane_id: int, x: float, speed: float, **driver) -> None:
    """A driver who never yields, unless ``driver`` (other parameters of it to set) says
    otherwise."""
    if lane_id >= env.layout.n_main:
        raise ValueError("situation: the ego's first change must enter a main lane")
    where = env.layout.main_lane_at(lane_id, x)
    if where is not None:
        never = {"cooperation": 0.0, **driver}
        env.traffic.spawn_idm(where[0], where[1], speed, speed, driver=never)


# cut-in: a scene is set when the ego is this far before the change zone (where every
# policy has driven the same ramp and taper); cut-out: at reset, since its first change
# may start at once
TRIGGER_BEFORE_ZONE_M = 40.0


def closing_non_yielder(env, rng: np.random.Generator) -> None:
    """A driver who never yields, at the speed limit in the target lane, timed to be
    beside the ego (its centre 0-8 m behind the ego's) as the zone opens (cut-out: now),
    the lane empty ahead of it: a change at once cuts across its path; it passes in a
    few seconds, and a change behind it is free."""
    lay, ego = env.layout, env.vehicle
    lane = _target_lane(env)
    speed = float(env.episode_config["main_speed_limit"]) * rng.uniform(0.97, 1.0)
    # cut-out's first change is feasible at once (the scene is set at reset)
    ahead = lay.zone[0] - float(ego.position[0]) if lay.scenario == "cut-in" else 0.0
    to_zone = max(ahead, 0.0)
    # where the ego will be as the zone opens, and when (its speed now: roughly)
    t = to_zone / max(float(ego.speed), 1.0)
    x = float(ego.position[0]) + to_zone - rng.uniform(0.0, 8.0) - speed * t
    _clear(env, lane, x - 30.0, lay.zone[1] + 60.0)
    _spawn(env, lane, x, speed)


def platoon(env, rng: np.random.Generator) -> None:
    """A tight platoon of 5-7 drivers who never yield, 0.5-0.7 s apart (and keeping that
    headway), at the ego's speed, its tail 0-15 m behind the ego: no gap beside the ego,
    and a free lane for 80 m behind the tail (the ego must drop back to use it)."""
    ego = env.vehicle
    lane = _target_lane(env)
    speed = float(ego.speed)
    size = int(rng.integers(5, 8))
    headway = rng.uniform(0.4, 0.6)
    spacing = 5.0 + speed * headway
    tail = float(ego.position[0]) - rng.uniform(0.0, 15.0)
    head = tail + (size - 1) * spacing
    _clear(env, lane, tail - 80.0, head + 40.0)
    for k in range(size):
        _spawn(env, lane, tail + k * spacing, speed, time_headway_s=headway)


def non_yielding_stream(env, rng: np.random.Generator) -> None:
    """A dense stream in the target lane from 350 m behind the ego to 0-40 m ahead of it,
    3-6 m/s faster than the ego, 0.4-0.6 s apart (and keeping it); each of its drivers
    never yields (60 %) or yields at once (c = 1): the gap beside the ego holds only if
    its follower yields, and there is no end of the stream to wait for within the zone.
    Which drivers yield shows only in how they move once the ego starts its change."""
    ego = env.vehicle
    lane = _target_lane(env)
    limit = float(env.episode_config["main_speed_limit"])
    speed = min(limit, float(ego.speed) + rng.uniform(3.0, 6.0))
    x0 = float(ego.position[0])
    head = x0 + rng.uniform(0.0, 40.0)
    _clear(env, lane, x0 - 400.0, head + 80.0)
    x = head
    while x > x0 - 350.0:
        headway = rng.uniform(0.4, 0.6)
        cooperation = 1.0 if rng.random() < STREAM_YIELDING else 0.0
        _spawn(env, lane, x, speed, cooperation=cooperation, time_headway_s=headway)
        x -= 5.0 + speed * headway


STREAM_YIELDING = 0.4  # the share of the stream's drivers who yield


SITUATIONS: dict[str, Callable] = {
    "non-yielding-stream": non_yielding_stream,
    "closing-non-yielder": closing_non_yielder,
    "platoon": platoon,
}
