"""Ground-truth snapshot of the traffic around the ego, one per simulation step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Columns of a vehicle state row, the paper's state tuple [px, py, vx, vy, ax, ay, lane_id].
STATE_FIELDS = ("px", "py", "vx", "vy", "ax", "ay", "lane_id")
N_STATE = len(STATE_FIELDS)


@dataclass(frozen=True)
class TruthFrame:
    """World-frame states of all other vehicles at time ``t``.

    ``states`` is (n, 7) in STATE_FIELDS order; ``target_lane`` is each vehicle's
    intended lane (its lane-change intention); ``ids`` are stable per episode.
    """

    t: float
    ids: np.ndarray
    states: np.ndarray
    target_lane: np.ndarray
