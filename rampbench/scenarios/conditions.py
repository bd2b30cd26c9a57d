"""Named traffic conditions, and the benchmark's training distribution: their mixture.

A condition is a set of config overrides for one episode (density, the drivers' mix, the
obstacle, and optionally a *situation*: a seeded family of scenes set up around the ego
at reset). ``condition: "mixture"`` (the environments' default) draws one component per
episode by its weight; evaluation reports the mixture and every named condition on the
same episode seeds for every method. The episode's condition is not in ``info`` (its
name would tell the drivers' mix): ``RampEnv.episode_condition`` has it.

*Critical* conditions are situations that occur on real ramps in which merging (or
leaving) at the first feasible moment is wrong; ``docs/conditions.md`` says why for each.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

MIXTURE = "mixture"


@dataclass(frozen=True)
class Condition:
    name: str
    description: str
    critical: bool
    config: dict = field(default_factory=dict)  # overrides of the scenario config
    weight: float = 0.0  # in the mixture


_MIXED = {"traffic": {"drivers": {"preset": "mixed"}}}
# cut-out's situations are set in the main lane the ego enters first: it starts two lanes
# from the exit (cut-in ignores the key)
_TWO_LANES_OUT = {"ego_lanes_from_exit": [2]}


def _with(extra: dict, base: dict = _MIXED) -> dict:
    out = copy.deepcopy(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition("low", "10 veh/km/lane, mixed drivers", False, _with({"density": "low"}), 0.15),
        Condition(
            "medium", "20 veh/km/lane, mixed drivers", False, _with({"density": "medium"}), 0.2
        ),
        Condition("high", "30 veh/km/lane, mixed drivers", False, _with({"density": "high"}), 0.15),
        Condition(
            "congested",
            "45 veh/km/lane, mixed drivers: small gaps, slow lanes",
            False,
            _with({"density": "congested"}),
            0.1,
        ),
        Condition(
            "non-yielding-heavy",
            "20 veh/km/lane; a dense stream passes in the target lane, 60 % of its drivers "
            "never yield, the rest yield at once: a gap holds only in front of one who yields",
            True,
            _with({"density": "medium", "situation": "non-yielding-stream", **_TWO_LANES_OUT}),
            0.1,
        ),
        Condition(
            "closing-non-yielder",
            "20 veh/km/lane; a fast driver who never yields closes in the target lane as the "
            "change zone opens",
            True,
            _with({"density": "medium", "situation": "closing-non-yielder", **_TWO_LANES_OUT}),
            0.1,
        ),
        Condition(
            "platoon",
            "20 veh/km/lane; a tight platoon of drivers who never yield passes the change "
            "zone as it opens, a wide gap behind it",
            True,
            _with({"density": "medium", "situation": "platoon", **_TWO_LANES_OUT}),
            0.1,
        ),
        Condition(
            "obstacle",
            "20 veh/km/lane; a parked car in the target lane within the change zone",
            True,
            _with({"density": "medium", "obstacle": True}),
            0.1,
        ),
        Condition(
            "highway-env",
            "20 veh/km/lane, highway-env's one driver who always yields (the benchmark's "
            "traffic before traffic 3; not in the mixture)",
            False,
            {"density": "medium", "traffic": {"drivers": {"preset": "highway-env"}}},
            0.0,
        ),
    )
}


class ConditionError(ValueError):
    """An unknown condition; the message names the key."""


def sets_traffic(given: dict) -> bool:
    """Does a config (or settings) dict choose the traffic itself — a density, the
    obstacle, a situation or the drivers' mix — without choosing a condition? Then it
    means exactly that traffic (condition None), not the mixture's."""
    if "condition" in given:
        return False
    drivers = isinstance(given.get("traffic"), dict) and "drivers" in given["traffic"]
    return drivers or any(key in given for key in ("density", "obstacle", "situation"))


def condition_names() -> list[str]:
    return [MIXTURE, *CONDITIONS]


def listing() -> list[dict]:
    """Every condition as ``rampbench list conditions --json`` prints it."""
    weights = {c.name: c.weight for c in CONDITIONS.values()}
    total = sum(weights.values())
    mix = ", ".join(f"{n} {w / total:.0%}" for n, w in weights.items() if w > 0)
    rows = [{"name": MIXTURE, "description": f"the training distribution: {mix}",
             "critical": False}]  # fmt: skip
    rows += [
        {"name": c.name, "description": c.description, "critical": c.critical}
        for c in CONDITIONS.values()
    ]
    return rows


def check(name: str | None) -> None:
    if name is not None and name != MIXTURE and name not in CONDITIONS:
        raise ConditionError(f"condition: one of {', '.join(condition_names())}, not {name!r}")


def episode_condition(name: str | None, rng: np.random.Generator) -> Condition | None:
    """The condition of one episode: ``name``'s, or one drawn from the mixture (always one
    draw from ``rng``, so that streams stay aligned); None: the config as given."""
    check(name)
    u = float(rng.random())
    if name is None:
        return None
    if name != MIXTURE:
        return CONDITIONS[name]
    components = [c for c in CONDITIONS.values() if c.weight > 0]
    weights = np.cumsum([c.weight for c in components])
    return components[int(np.searchsorted(weights, u * weights[-1], side="right"))]
