"""A ramp episode's scene, built from its config at reset: the road, the traffic around
the ego, the ego itself, and the scenario's own vehicles — a ramp (cut-in) or exit
(cut-out) vehicle, the obstacle variant's parked vehicle, and a cut-out condition's
situation (a cut-in situation is set later, as the ego nears the change zone)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.road import Road

from rampbench.road.geometry import BUILDERS, Layout
from rampbench.scenarios.situations import SITUATIONS, TRIGGER_BEFORE_ZONE_M
from rampbench.traffic.flow import StationaryVehicle, Traffic
from rampbench.vehicle.ego import PIDVehicle


@dataclass
class Scene:
    """What an episode starts from; the names are the environment's, so that a
    situation (``scenarios.situations``) sets itself up on either."""

    road: Road
    layout: Layout
    traffic: Traffic
    vehicle: PIDVehicle
    episode_config: dict
    situation_at: float | None = None  # cut-in: the ego x at which the situation is set


def build_scene(cfg: dict, rng: np.random.Generator, driver_rng: np.random.Generator) -> Scene:
    """The scene of an episode config ``cfg``: ``rng`` draws the road, the traffic and
    the scenario's vehicles, ``driver_rng`` the drivers' parameters."""
    road, layout = BUILDERS[cfg["scenario"]](cfg, cfg["fast"], rng)
    road.record_history = cfg.get("show_trajectories", False)
    traffic = Traffic(road, layout, rng, cfg, driver_rng)
    ego_lane = layout.ego_lane
    if layout.scenario == "cut-out":
        k = int(rng.choice(cfg["ego_lanes_from_exit"]))
        ego_lane = (ego_lane[0], ego_lane[1], layout.n_main - k)
    lane = road.network.get_lane(ego_lane)
    ego = PIDVehicle(
        road,
        lane.position(layout.ego_s, 0.0),
        lane.heading_at(layout.ego_s),
        layout.ego_speed,
        config=cfg["pid"],
    )
    ego.dt = 1.0 / cfg["simulation_frequency"]
    ego.set_command(ego.lane_index, 20.0, layout.ego_speed)
    ego.vid = 0
    road.vehicles.append(ego)
    traffic.ego = ego
    ego_x = float(ego.position[0])
    ego_lane_id = layout.lane_ids[ego.lane_index]
    traffic.populate(ego_x, ego_lane_id)
    scene = Scene(road, layout, traffic, ego, cfg)
    _add_scenario_vehicles(scene, rng)
    road.invalidate()
    return scene


def _add_scenario_vehicles(scene: Scene, rng: np.random.Generator) -> None:
    cfg, lay, road = scene.episode_config, scene.layout, scene.road
    x0, x1 = lay.zone
    if lay.scenario == "cut-in":
        if rng.random() < cfg["traffic"]["ramp_vehicle_prob"]:
            s = lay.ego_s + rng.uniform(30.0, 80.0)
            scene.traffic.spawn_idm(
                ("j", "k", 0),
                s,
                cfg["main_speed_limit"] * 0.9,
                20.0,
                scene.traffic.merging_class,
            )
        where = lay.main_lane_at(lay.n_main - 1, 0.5 * (x0 + x1))
        assert where is not None
        obstacle_lane = where[0]
        # parked where the ego can still pass it on the acceleration lane and change
        # behind it (a change must start before the lane's last 5 m), and where a
        # change started as the zone opens ends behind it
        near, far = cfg["traffic"]["obstacle_room_m"]
        obstacle_x = x1 - rng.uniform(float(near), float(far))
    else:
        if rng.random() < cfg["traffic"]["exit_vehicle_prob"]:
            lane = ("b", "c", lay.n_main)
            scene.traffic.spawn_idm(lane, rng.uniform(5.0, 60.0), 20.0, 20.0)
        obstacle_lane = ("b", "c", lay.n_main)
        obstacle_x = rng.uniform(x0 + 10.0, x0 + 35.0)
    if cfg["obstacle"]:
        lane = road.network.get_lane(obstacle_lane)
        s = obstacle_x - lane.start[0]
        # Clear the spot, then park the construction vehicle there.
        road.vehicles[:] = [
            v
            for v in road.vehicles
            if v is scene.vehicle
            or lay.lane_ids.get(v.lane_index) != lay.lane_ids[obstacle_lane]
            or abs(v.position[0] - obstacle_x) > 20.0
        ]
        parked = StationaryVehicle(road, lane.position(s, 0.0), lane.heading_at(s), 0.0)
        scene.traffic._add(parked)
    if cfg["situation"] is not None:
        if lay.scenario == "cut-in":
            scene.situation_at = x0 - TRIGGER_BEFORE_ZONE_M
        else:
            SITUATIONS[cfg["situation"]](scene, rng)
