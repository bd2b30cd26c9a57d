"""The compiled traffic core drives exactly the traffic of highway-env's objects.

The full check (≥ 20 whole episodes per scenario and density) is
``benchmarks/core_equivalence.py``; these are its short form plus the parts a whole
episode rarely reaches (forced crashes, the cache across processes)."""

import copy
import subprocess
import sys

import numpy as np
import pytest

from rampbench.scenarios import make
from rampbench.traffic.collisions import polygons_intersecting
from rampbench.traffic.flow import compiled_traffic


def _trajectory(scenario: str, seed: int, decisions: int, **config) -> list[dict]:
    env = make(scenario, config)
    _, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(decisions):
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        _, _, terminated, truncated, info = env.step(action)
        out.append({v.vid: (*v.position, v.heading, v.speed, v.crashed) for v in env.road.vehicles})
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize(
    ("scenario", "density", "obstacle"),
    [("cut-in", "medium", False), ("cut-out", "high", False), ("cut-in", "low", True)],
)
def test_whole_episodes_equal_stock_objects(scenario, density, obstacle):
    for seed in (11, 12):
        compiled = _trajectory(scenario, seed, 60, density=density, obstacle=obstacle)
        stock = _trajectory(scenario, seed, 60, density=density, obstacle=obstacle, fast=False)
        assert len(compiled) == len(stock)
        for a, b in zip(compiled, stock, strict=True):
            assert a.keys() == b.keys()
            for vid, state in b.items():
                np.testing.assert_allclose(a[vid][:4], state[:4], atol=1e-6, rtol=0)
                assert a[vid][4] == state[4]


def test_the_stock_reference_and_the_object_path_have_no_core():
    for config, has_core in (({}, True), ({"fast": False}, False),
                             ({"traffic_core": "objects"}, False)):  # fmt: skip
        env = make("cut-in", config)
        env.reset(seed=0)
        assert (env.road.core is not None) == has_core
    with pytest.raises(ValueError, match="traffic_core"):
        make("cut-in", {"traffic_core": "gpu"}).reset(seed=0)


def test_forced_overlaps_crash_and_push_apart_as_stock():
    """Vehicles dropped onto the ego: the same crash flags, impacts and positions after
    two steps (the impact is applied in the step after the collision)."""
    for scenario in ("cut-in", "cut-out"):
        env = make(scenario, {"density": "high"})
        for seed in range(3):
            env.reset(seed=seed)
            road = env.road
            for j, v in enumerate(road.vehicles[1:4]):
                v.position = env.vehicle.position + np.array([1.0 + j, 0.3 * j])
            road.invalidate()
            twin = copy.deepcopy(road)
            twin.fast, twin.core = False, None
            for _ in range(2):
                for r in (road, twin):
                    r.act()
                    r.step(0.1)
            assert any(v.crashed for v in road.vehicles)
            for a, b in zip(road.vehicles, twin.vehicles, strict=True):
                assert a.crashed == b.crashed
                np.testing.assert_allclose(a.position, b.position, atol=1e-9, rtol=0)
                assert (a.impact is None) == (b.impact is None)


def test_polygon_test_matches_highway_env():
    from highway_env import utils

    rng = np.random.default_rng(0)
    for _ in range(300):
        boxes = []
        for _ in range(2):
            x, y, h = rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(-0.5, 0.5)
            c, s = np.cos(h), np.sin(h)
            pts = np.array([[-2.5, -1], [-2.5, 1], [2.5, 1], [2.5, -1]]) @ np.array(
                [[c, s], [-s, c]]
            ) + np.array([x, y])
            boxes.append(np.vstack([pts, pts[:1]]))
        da, db = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        inter, will, tx, ty = polygons_intersecting(boxes[0], boxes[1], *da, *db)
        s_inter, s_will, s_t = utils.are_polygons_intersecting(boxes[0], boxes[1], da, db)
        assert (inter, will) == (s_inter, s_will)
        if will:
            np.testing.assert_allclose((tx, ty), s_t, atol=1e-12)


def test_forks_share_the_core_but_not_the_state():
    env = make("cut-out")
    env.reset(seed=3)
    road = env.road
    road.act()
    road.step(0.1)
    twin = copy.deepcopy(road)
    assert twin.core is road.core is compiled_traffic(road.network)
    assert road.core_state is not None and twin.core_state is None
    before = [v.position.copy() for v in road.vehicles]
    twin.act()
    twin.step(0.1)
    assert all(a is b for a, b in zip(twin.core_state.entities, twin.vehicles, strict=False))
    for v, x in zip(road.vehicles, before, strict=True):
        np.testing.assert_array_equal(v.position, x)
    moved = [
        (a.position != b.position).any() for a, b in zip(road.vehicles, twin.vehicles, strict=True)
    ]
    assert any(moved)


def _array_states(road) -> dict[int, tuple]:
    """Every vehicle's position, speed and lane as the kernels' arrays hold them."""
    from rampbench.traffic import kernels as k

    state, keys = road.core_state, road.core.table.keys
    return {
        state.entities[r].vid: (state.ef[r, k.X], state.ef[r, k.Y], state.ef[r, k.SPEED],
                                keys[state.ei[r, k.LANE]])
        for r in state.driven
    }  # fmt: skip


def _object_states(vehicles) -> dict[int, tuple]:
    return {v.vid: (v.position[0], v.position[1], v.speed, v.lane_index) for v in vehicles}


def test_driven_vehicles_are_written_back_when_read():
    """Between steps the driven vehicles' objects lag the arrays; every way of reaching
    them (``road.vehicles``, a neighbour query, a copy) brings them up to date first."""
    env = make("cut-in")
    env.reset(seed=5)
    road, ego = env.road, env.vehicle
    for _ in range(3):
        road.act()
        road.step(0.1)
    assert road.core_state.stale
    in_arrays = _array_states(road)
    lagging = _object_states(v for v in road._vehicles if v.vid in in_arrays)
    assert lagging != in_arrays  # the objects were not written at every step
    front, rear = road.neighbour_vehicles(ego, ego.lane_index)
    for v in (front, rear):
        if v is not None:
            assert _object_states([v])[v.vid] == in_arrays[v.vid]
    twin = copy.deepcopy(road)
    assert _object_states(v for v in twin._vehicles if v.vid in in_arrays) == in_arrays
    assert not road.core_state.stale  # the copy wrote the original's objects first
    road.step(0.1)
    in_arrays = _array_states(road)
    assert _object_states(v for v in road.vehicles if v.vid in in_arrays) == in_arrays


def test_kernels_compile_once_and_load_from_the_cache_in_a_new_process():
    """A second process (a test run, a grid worker, a Ray worker) reads the compiled
    kernels from numba's on-disk cache instead of compiling them again."""
    code = (
        "import numpy as np\n"
        "from rampbench.scenarios import make\nfrom rampbench.traffic import kernels as k\n"
        "env = make('cut-in'); env.reset(seed=0); env.step(0)\n"
        "print(len(k.act.stats.cache_hits), len(k.act.stats.cache_misses))\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    hits, misses = map(int, out.stdout.split())
    assert hits >= 1 and misses == 0


@pytest.mark.parametrize("scenario", ["cut-in", "cut-out"])
def test_trace_lead_and_offset_from_the_arrays_equal_the_objects(scenario):
    """The trace's target-lane offset, leader gap and leader speed read from the compiled
    core's arrays equal those of the objects' own methods (lane.local_coordinates,
    Road.neighbour_vehicles, Vehicle.lane_distance_to), to the bit."""
    from rampbench.scenarios.truth import lead_and_offset

    env = make(scenario, {"density": "high"})
    env.reset(seed=4)
    leaders = 0
    for k in range(30):
        env.step(3 if k % 10 == 5 else 1)  # lane changes now and then
        compiled = lead_and_offset(env.road, env.vehicle)
        core, env.road.core = env.road.core, None  # the objects' methods
        try:
            objects = lead_and_offset(env.road, env.vehicle)
        finally:
            env.road.core = core
        np.testing.assert_array_equal(np.array(compiled), np.array(objects))
        leaders += not np.isnan(compiled[1])
        if env._outcome is not None:
            break
    assert leaders > 5  # there was a leader to measure most of the time
