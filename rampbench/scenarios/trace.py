"""Per-simulation-step record of an episode: the ego and the traffic near it."""

from __future__ import annotations

import numpy as np
from numba import njit

EGO_COLUMNS = (
    "t", "x", "y", "speed", "accel", "heading", "lane_id", "target_lane_id",
    "lat_to_target", "lead_gap", "lead_speed",
)  # fmt: skip
OTHER_COLUMNS = ("t", "vid", "x", "y", "lane_id", "speed", "static")  # static: parked
CF_COLUMNS = ("t0", "t", "vid", "x", "lane_id", "speed")  # the traffic without the ego


class Trace:
    """Rows appended every simulation step; ``ego()`` and ``others()`` return arrays."""

    def __init__(self, radius: float = 200.0) -> None:
        self.radius = radius
        self._ego: list[tuple[float, ...]] = []
        self._others: list[np.ndarray] = []
        self._counterfactual: list[np.ndarray] = []

    def record(self, ego_row: tuple[float, ...], others: np.ndarray) -> None:
        """``others`` has OTHER_COLUMNS without t; rows farther than ``radius`` are dropped."""
        self._ego.append(ego_row)
        if len(others):
            self._others.append(_near(others, ego_row[0], ego_row[1], self.radius))

    def add_counterfactual(self, rows: np.ndarray) -> None:
        """One lane change's counterfactual traffic (CF_COLUMNS), from its start to 5 s
        after it completed (rampbench.traffic.counterfactual)."""
        self._counterfactual.append(rows)

    def counterfactual(self) -> dict[str, np.ndarray] | None:
        """None when the episode ran without counterfactual traffic."""
        if not self._counterfactual:
            return None
        arr = np.concatenate(self._counterfactual)
        return {c: arr[:, i] for i, c in enumerate(CF_COLUMNS)}

    def ego(self) -> dict[str, np.ndarray]:
        arr = np.asarray(self._ego, dtype=float).reshape(-1, len(EGO_COLUMNS))
        return {c: arr[:, i] for i, c in enumerate(EGO_COLUMNS)}

    def others(self) -> dict[str, np.ndarray]:
        arr = np.concatenate(self._others) if self._others else np.zeros((0, len(OTHER_COLUMNS)))
        return {c: arr[:, i] for i, c in enumerate(OTHER_COLUMNS)}


@njit(cache=True)
def _near(others, t, x, radius):
    """The rows of ``others`` within ``radius`` of ``x`` (along the road), ``t`` first."""
    n, width = others.shape
    keep = 0
    for i in range(n):
        keep += abs(others[i, 1] - x) <= radius
    block = np.empty((keep, width + 1))
    row = 0
    for i in range(n):
        if abs(others[i, 1] - x) <= radius:
            block[row, 0] = t
            block[row, 1:] = others[i]
            row += 1
    return block
