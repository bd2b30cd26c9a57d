"""The ramp environments ``rampbench/CutIn-v0`` and ``rampbench/CutOut-v0``.

One decision (default 2 Hz) runs several simulation steps (default 10 Hz) in which the
shared PID loops of the ego track the decided waypoint and speed; V2V messages are
broadcast and filtered at every simulation step, and the episode ends at the first
simulation step with an outcome:

* ``success``  cut-in: on a main lane before the acceleration lane ends, then at goal x;
               cut-out: ``success_along_ramp`` metres along the exit ramp;
* ``collision`` with a vehicle or an obstacle;
* ``off_road``  the ego's centre left the drivable lanes;
* ``timeout``   the time limit passed, or (cut-out) the exit was passed and the goal
               can no longer be reached (``info["reason"] == "missed_exit"``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.road import LaneIndex

from rampbench.control.following import acceleration_ceiling
from rampbench.control.following import constants as following_constants
from rampbench.control.planner import (
    Command,
    WaypointPlanner,
    action_mask,
    local_lane_speed,
)
from rampbench.metrics import OUTCOMES, SPEED_IMPACT_AFTER_S
from rampbench.road.geometry import Layout
from rampbench.scenarios.conditions import episode_condition, sets_traffic
from rampbench.scenarios.observation import EGO_FEATURES, action_space, observation_space, observe
from rampbench.scenarios.outcome import check_outcome
from rampbench.scenarios.ramp_config import scenario_defaults
from rampbench.scenarios.reward import REWARD_COMPONENTS, REWARD_EVENTS, EpisodeReward
from rampbench.scenarios.scene import build_scene
from rampbench.scenarios.situations import SITUATIONS
from rampbench.scenarios.trace import Trace
from rampbench.scenarios.truth import lead_and_offset, others_rows, target_lane_gaps, truth_frame
from rampbench.sensing import Sensor
from rampbench.traffic.counterfactual import Counterfactual
from rampbench.traffic.flow import StationaryVehicle


def deep_update(base: dict, extra: dict) -> dict:
    """``base`` updated in place with ``extra``, nested dicts merged key by key."""
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            deep_update(base[key], value)
        else:
            base[key] = value
    return base


class RampEnv(AbstractEnv):
    """Shared machinery of both ramp scenarios; subclasses set ``SCENARIO``."""

    SCENARIO = ""
    layout: Layout  # set by reset(), which AbstractEnv.__init__ calls
    trace: Trace | None
    planner: WaypointPlanner
    observation_space: gym.spaces.Dict
    action_space: gym.spaces.Space

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update(scenario_defaults(cls.SCENARIO))
        return config

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        merged = self.default_config()
        if config:
            self._merge(merged, copy.deepcopy(config))
        self.trace = None
        # called with the env after every simulation step (rampbench.render's frames)
        self.frame_sink: Callable[[RampEnv], None] | None = None
        super().__init__(merged, render_mode)

    # -- gymnasium plumbing ---------------------------------------------------------
    @staticmethod
    def _merge(base: dict, config: dict) -> None:
        deep_update(base, config)
        if sets_traffic(config):  # a density (drivers, ...) given alone means itself
            base["condition"] = None

    def configure(self, config: dict) -> None:
        if config:
            self._merge(self.config, config)
        if self.config["offscreen_rendering"] is None:
            self.config["offscreen_rendering"] = self.render_mode != "human"

    def define_spaces(self) -> None:
        self.observation_space = observation_space(int(self.config["sensing"]["max_neighbours"]))
        self.action_space = action_space(
            self.config["action_mode"], float(self.config["main_speed_limit"])
        )
        self.action_type = None
        self.observation_type = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        gym.Env.reset(self, seed=seed)
        if options and "config" in options:
            self.configure(options["config"])
        # every object made from the config is made here, so that a new config (above,
        # or env.configure between episodes) takes effect at the next reset
        self.planner = WaypointPlanner(self.config["planner"])
        self.update_metadata()
        self.define_spaces()
        self.time = 0.0
        self.steps = 0
        self.done = False
        seeds = self.np_random.integers(0, 2**63 - 1, size=5)
        condition = episode_condition(
            self.config["condition"], np.random.default_rng(int(seeds[4]))
        )
        self.episode_condition = condition.name if condition is not None else None
        self.episode_config = copy.deepcopy(self.config)
        if condition is not None:
            deep_update(self.episode_config, copy.deepcopy(condition.config))
        traffic_rng = np.random.default_rng(int(seeds[0]))
        self._build(traffic_rng, np.random.default_rng(int(seeds[3])))
        self.sensor = Sensor(self.config["sensing"], np.random.default_rng(int(seeds[1])))
        self.sensor.reset(0.0)
        self.trace = Trace() if self.config["record_trace"] else None
        self._outcome: str | None = None
        self._reason = ""
        self._merged_x: float | None = None
        self._lc_start: int | None = None
        self._lc_from = self._lc_to = -1  # lane ids of the change in progress
        self._lc_started: dict | None = None  # the gaps a lane change started into
        self._forks: list[Counterfactual] = []  # one per lane change, until 5 s after it
        self._view: tuple[float, dict] | None = None  # the sensed view of one time
        self._following = following_constants(self.config["following"])
        self._static_ids = [v.vid for v in self.road.vehicles if isinstance(v, StationaryVehicle)]
        self._events = dict.fromkeys(REWARD_EVENTS, 0.0)
        self._episode_reward = EpisodeReward(self.config["reward"])
        self._reward_parts = dict.fromkeys(REWARD_COMPONENTS, 0.0)
        self._lane_changes = 0
        self._sense_and_record(prime=True)
        obs = self._observe()
        return obs, self._info()

    def _build(self, rng: np.random.Generator, driver_rng: np.random.Generator) -> None:
        scene = build_scene(self.episode_config, rng, driver_rng)
        self.road, self.layout, self.traffic = scene.road, scene.layout, scene.traffic
        self.vehicle = scene.vehicle
        self._situation_at = scene.situation_at

    # -- one decision -----------------------------------------------------------------
    def step(self, action):
        if self.road is None or self.vehicle is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        self._events = dict.fromkeys(REWARD_EVENTS, 0.0)
        self._lc_started = None
        rear_before = self._rear_speeds()
        self._apply(self._command(action))
        frames = int(cfg["simulation_frequency"] // cfg["policy_frequency"])
        dt = 1.0 / cfg["simulation_frequency"]
        for _ in range(frames):
            self._follow()
            self.road.act()
            self.road.step(dt)
            self.steps += 1
            self.time = self.steps * dt
            for fork in self._forks:
                fork.step(dt)
            self._track_lane_change()
            self._record_forks()
            self._sense_and_record()
            if self.frame_sink is not None:
                self.frame_sink(self)
            self._outcome, self._reason, self._merged_x = check_outcome(
                self.vehicle, self.layout, self.time, self.config["duration"], self._merged_x
            )
            if self._outcome is not None:
                break
        if self._outcome is None:
            self.traffic.maintain(float(self.vehicle.position[0]))
            if self._situation_at is not None and self.vehicle.position[0] >= self._situation_at:
                self._situation_at = None
                SITUATIONS[self.episode_config["situation"]](self, self.traffic.rng)
                self.road.invalidate()
            for fork in self._forks:
                fork.maintain(float(self.vehicle.position[0]))
        else:  # the episode ended within 5 s of completed changes: keep what they have
            for fork in self._forks:
                if fork.t_end is not None and self.trace is not None:
                    self.trace.add_counterfactual(fork.table())
            self._forks = []
        self._speed_impact(rear_before)
        obs = self._observe()
        reward = self._reward()
        cut = (
            self._outcome == "timeout"
            and self._reason == "time_limit"
            and not self.config["time_limit_terminal"]
        )
        terminated = self._outcome is not None and not cut
        truncated = cut
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _command(self, action) -> Command:
        speed_limit = self.speed_limit()
        if self.config["action_mode"] == "hierarchical":
            return self.planner.command(
                int(action), self.vehicle.speed, speed_limit, self._target_lane_speed()
            )
        a = np.asarray(action, dtype=float).reshape(-1)
        return Command(
            change_lane=bool(a[0] > 0.5),
            lookahead_m=float(np.clip(a[1], 5.0, 100.0)),
            target_speed=float(np.clip(a[2], 0.0, speed_limit)),
            headway_s=float(self.planner.config["command_headway_s"]),
        )

    def _sensed_view(self) -> dict[str, np.ndarray]:
        """The ego's sensed traffic now, per track: x and y relative to the ego, lane id,
        the lane it announces over V2V (its target lane) and speed."""
        if self._view is not None and self._view[0] == self.time:
            return self._view[1]  # (each sensing drops it: new messages)
        view = self.sensor.view(self.time, self.vehicle.position)
        self._view = (self.time, view)
        return view

    def _goal_lane(self) -> int | None:
        """The lane one step toward the goal, if the ego is not in a goal lane."""
        lay = self.layout
        lane_id = lay.lane_ids[self.vehicle.lane_index]
        return None if lane_id in lay.goal_lanes else lane_id + lay.goal_direction

    def _target_lane_speed(self) -> float | None:
        target = self._goal_lane()
        if target is None:
            return None
        view = self._sensed_view()
        return local_lane_speed(
            view["rel_x"], view["lane"], view["speed"], target,
            self.planner.config["local_range_m"],
        )  # fmt: skip

    def _follow(self) -> None:
        """Car following at the simulation rate, from the sensed view (control.following)."""
        ego, lay = self.vehicle, self.layout
        lane = lay.lane_ids[ego.lane_index]
        target = lay.lane_ids[ego.target_lane_index]
        dead_end = lay.dead_ends.get(lane)
        if dead_end is not None and ego.lane.end[0] < dead_end - 1.0:
            # the ramp's approach and taper do not end, they lead onto the acceleration
            # lane: its end binds only on the lane that actually ends there
            dead_end = None
        # IDM's free-road term at the lane's limit: the PID already tracks the command's
        # speed, car following only adds the leaders' and the lane end's constraints
        ego.acceleration_ceiling = acceleration_ceiling(
            float(ego.speed), self.speed_limit(), ego.headway, self._sensed_view(),
            lane, target,
            (dead_end - float(ego.position[0])) if dead_end is not None else None,
            self._following,
        )  # fmt: skip

    def action_mask(self) -> np.ndarray:
        """Feasible hierarchical actions now: lane change only where one toward the goal
        is possible (int8, gymnasium's convention)."""
        return action_mask(self.lane_change_target() is not None)

    def lane_change_target(self) -> LaneIndex | None:
        """The lane one step toward the goal on the ego's current road, if a lane change
        is possible from here (and not already done)."""
        ego, lay = self.vehicle, self.layout
        current = ego.lane_index
        lane_id = lay.lane_ids[current]
        if lane_id in lay.goal_lanes:
            return None
        target_id = lane_id + lay.goal_direction
        _from, _to, _ = current
        for k, _lane in enumerate(self.road.network.graph[_from][_to]):
            if lay.lane_ids.get((_from, _to, k)) == target_id:
                lane = self.road.network.get_lane((_from, _to, k))
                s, _ = lane.local_coordinates(ego.position)
                if 0.0 <= s < lane.length - 5.0:
                    return (_from, _to, k)
        return None

    def _apply(self, command: Command) -> None:
        ego = self.vehicle
        # A lane change where none is possible (or left) degrades to keeping the lane.
        target = (self.lane_change_target() if command.change_lane else None) or ego.lane_index
        ego.set_command(target, command.lookahead_m, command.target_speed, command.headway_s)

    def hidden_drivers(self) -> dict[int, dict[str, float]]:
        """The privileged channel: each traffic driver's hidden parameters
        (:class:`rampbench.traffic.drivers.Driver`) by vehicle id. No observation or
        ``info`` carries them; only a privileged reference may call this."""
        return {
            int(v.vid): v.driver.as_dict()
            for v in self.road.vehicles
            if getattr(v, "driver", None) is not None
        }

    def speed_limit(self) -> float:
        limit = self.vehicle.lane.speed_limit
        return float(limit if limit is not None else self.config["main_speed_limit"])

    # -- per simulation step ----------------------------------------------------------
    def _sense_and_record(self, prime: bool = False) -> None:
        frame = truth_frame(self.road, self.vehicle, self.layout.lane_ids, self.time)
        ego = self.vehicle
        if prime:
            self.sensor.prime(frame, ego.position)
        else:
            self.sensor.sense(frame, ego.position)
        self._view = None  # new messages: a new view
        self._last_frame = frame
        if self.trace is None:
            return
        lane_ids = self.layout.lane_ids
        lat, gap, lead_speed = lead_and_offset(self.road, ego)
        self.trace.record(
            (
                self.time,
                float(ego.position[0]),
                float(ego.position[1]),
                float(ego.speed),
                float(ego.action["acceleration"]),
                float(ego.heading),
                lane_ids.get(ego.lane_index, -1),
                lane_ids.get(ego.target_lane_index, -1),
                lat,
                gap,
                lead_speed,
            ),  # fmt: skip
            others_rows(frame, self._static_ids),
        )

    def _track_lane_change(self) -> None:
        """Count lane changes toward the goal: started when the target lane differs from
        the lane, completed within 0.5 m of the target centre line, aborted when the
        target changes first (a re-targeted change starts anew at once, as
        :func:`rampbench.metrics.lane_change_events` reads it)."""
        ego, lay = self.vehicle, self.layout
        lane_id = lay.lane_ids[ego.lane_index]
        target_id = lay.lane_ids[ego.target_lane_index]
        if self._lc_start is not None:
            if target_id == self._lc_to and lane_id == self._lc_to:
                _, lat = ego.lane.local_coordinates(ego.position)
                if abs(lat) < 0.5:
                    self._events["lc_success"] += 1.0
                    self._lane_changes += 1
                    self._lc_start = None
                    if self._forks and self._forks[-1].t_end is None:
                        self._forks[-1].t_end = round(self.time, 9)
                    if lay.scenario == "cut-in" and lane_id in lay.goal_lanes:
                        self._merged_x = float(ego.position[0])
                return
            if target_id == self._lc_to:
                return
            self._events["lc_fail"] += 1.0
            self._lc_start = None
            if self._forks and self._forks[-1].t_end is None:
                self._forks.pop()  # an aborted change is not scored
        if target_id != lane_id:
            self._lc_start = self.steps
            self._lc_from = lane_id
            self._lc_to = target_id
            self._lc_started = target_lane_gaps(self.road, ego, self.time)
            unsafe = self._episode_reward.is_unsafe_start(self._lc_started)
            self._lc_started["unsafe"] = unsafe  # eq. 7's definition, for every method
            if unsafe:
                self._events["lc_unsafe"] += 1.0
            if self.config["counterfactual_dv"] and self.trace is not None:
                self._forks.append(
                    Counterfactual(self.road, self.traffic, ego, lay.lane_ids, round(self.time, 9))
                )

    def _record_forks(self) -> None:
        """Keep each counterfactual's speeds until 5 s after its change completed."""
        running = []
        for fork in self._forks:
            if fork.t_end is not None and self.time > fork.t_end + SPEED_IMPACT_AFTER_S + 1e-6:
                if self.trace is not None:
                    self.trace.add_counterfactual(fork.table())
                continue
            fork.record()
            running.append(fork)
        self._forks = running

    # -- reward eq. 7 -----------------------------------------------------------------
    def _rear_speeds(self) -> dict[int, float]:
        """Speeds of the vehicles up to 100 m behind the ego in its lane, by id (v2: the
        nearest alone, the ego's follower)."""
        ego, lane_ids = self.vehicle, self.layout.lane_ids
        lane_id = lane_ids[ego.lane_index]
        x = ego.position[0]
        behind = {
            v.vid: (x - v.position[0], v.speed)
            for v in self.road.vehicles
            if v is not ego
            and not isinstance(v, StationaryVehicle)
            and lane_ids.get(v.lane_index) == lane_id
            and 0.0 < x - v.position[0] <= 100.0
        }
        if self._episode_reward.follower_only and behind:
            nearest = min(behind, key=lambda k: behind[k][0])
            behind = {nearest: behind[nearest]}
        return {k: speed for k, (_, speed) in behind.items()}

    def _speed_impact(self, before: dict[int, float]) -> None:
        after = {v.vid: v.speed for v in self.road.vehicles if v.vid in before}
        common = [k for k in before if k in after]
        if common:
            delta = float(np.mean([after[k] - before[k] for k in common]))
            self._events["speed_impact"] = min(0.0, delta)

    def _reward(self) -> float:
        self._reward_parts = self._episode_reward.parts(
            self._events, self._outcome, self.time / self.config["duration"]
        )
        return float(sum(self._reward_parts.values()))

    # -- observation and info ---------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        return observe(self)

    def _info(self) -> dict:
        ego = self.vehicle
        return {
            "outcome": self._outcome,
            "reason": self._reason,
            "success": self._outcome == "success",
            "time": self.time,
            "speed": float(ego.speed),
            "lane_id": self.layout.lane_ids[ego.lane_index],
            "lane_changes": self._lane_changes,
            "changing_lane": self._lc_start is not None,
            "lane_change_start": self._lc_started,  # this decision's, else None
            "rewards": dict(self._reward_parts),
            "action_mask": self.action_mask(),
            "scenario": self.layout.scenario,
        }

    def _is_terminated(self) -> bool:
        return self._outcome is not None

    def _is_truncated(self) -> bool:
        return False

    def _reset(self) -> None:  # AbstractEnv hook; reset() builds the scene itself
        raise NotImplementedError


class CutInEnv(RampEnv):
    """Ego starts on the on-ramp and must merge before the acceleration lane ends."""

    SCENARIO = "cut-in"


class CutOutEnv(RampEnv):
    """Ego starts 1-2 lanes from the deceleration lane and must take the exit ramp."""

    SCENARIO = "cut-out"


__all__ = ["OUTCOMES", "REWARD_COMPONENTS", "EGO_FEATURES", "CutInEnv", "CutOutEnv", "RampEnv"]
