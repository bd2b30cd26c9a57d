"""Ground truth -> V2V messages -> Kalman tracks -> the N nearest vehicles, ego-relative.

Modes:
* ``kalman`` (default): V2V messages filtered per vehicle, predicted to "now";
* ``raw``: the latest V2V message of each vehicle as it is (noisy and late);
* ``onboard``: no V2V; the ego's own sensors see a shorter range, without latency or
  loss and without lane intentions, filtered as in ``kalman``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rampbench.sensing.kalman import FILTERS, FilterpyBank, KalmanBank
from rampbench.sensing.truth import N_STATE, TruthFrame
from rampbench.sensing.v2v import V2VChannel

MODES = ("kalman", "raw", "onboard")


def default_config() -> dict:
    """Sensing defaults (ours; the paper gives none)."""
    return {
        "mode": "kalman",
        "max_neighbours": 16,
        "range_m": 150.0,  # V2V range
        "onboard_range_m": 60.0,  # no-V2V sensor range
        "rate_hz": 5.0,  # message rate (DSRC allows 10 Hz; 5 keeps the filters cheap)
        "latency_s": 0.1,
        "loss_prob": 0.1,
        "noise_pos": 0.5,  # [m]
        "noise_vel": 0.3,  # [m/s]
        "noise_acc": 0.3,  # [m/s^2]
        "jerk_std": 2.0,  # process noise of the constant-acceleration model [m/s^3]
        "max_track_age_s": 1.0,  # a track without messages for longer is dropped
        "filter": "batched",  # all tracks in arrays; "filterpy": one KalmanFilter each
    }


class Sensor:
    """Turns one ground-truth frame per simulation step into the ego's view."""

    def __init__(self, config: dict | None, rng: np.random.Generator) -> None:
        self.config = default_config()
        if config:
            self.config.update(config)
        mode = self.config["mode"]
        if mode not in MODES:
            raise ValueError(f"unknown sensing mode {mode!r}; choose from {', '.join(MODES)}")
        c = self.config
        onboard = mode == "onboard"
        self.channel = V2VChannel(
            rng,
            range_m=c["onboard_range_m"] if onboard else c["range_m"],
            rate_hz=c["rate_hz"],
            latency_s=0.0 if onboard else c["latency_s"],
            loss_prob=0.0 if onboard else c["loss_prob"],
            noise_pos=c["noise_pos"],
            noise_vel=c["noise_vel"],
            noise_acc=c["noise_acc"],
        )
        if c["filter"] not in FILTERS:
            raise ValueError(f"unknown sensing filter {c['filter']!r}; choose from {FILTERS}")
        self.mode = mode
        self.n = int(c["max_neighbours"])
        self.tracks = self._bank()
        self._looked: tuple[float, tuple] | None = None  # (t, estimates) of the last look
        self.last: dict[int, tuple[float, np.ndarray, float]] = {}  # raw: (t, state, intent)

    def _bank(self) -> KalmanBank | FilterpyBank:
        bank = KalmanBank if self.config["filter"] == "batched" else FilterpyBank
        return bank(self.channel.sigma, self.config["jerk_std"])

    def reset(self, t0: float = 0.0) -> None:
        self.channel.reset(t0)
        self.tracks = self._bank()
        self._looked = None
        self.last = {}

    def prime(self, frame: TruthFrame, ego_xy: np.ndarray) -> None:
        """Start-up: one noisy message from every vehicle in range, received at once
        (without it the first decision of an episode would be taken blind)."""
        channel = self.channel
        latency, loss = channel.latency_s, channel.loss_prob
        channel.latency_s, channel.loss_prob = 0.0, 0.0
        try:
            self.sense(frame, ego_xy)
        finally:
            channel.latency_s, channel.loss_prob = latency, loss

    def sense(self, frame: TruthFrame, ego_xy: np.ndarray) -> None:
        """Called every simulation step: vehicles broadcast, arrived messages are used."""
        self._looked = None
        self.channel.broadcast(frame, ego_xy)
        for b in self.channel.deliver(frame.t):
            if self.mode == "raw":
                for vid, state, target in zip(
                    b.senders.tolist(), b.states, b.target_lane.tolist(), strict=True
                ):
                    prev = self.last.get(vid)
                    if prev is None or prev[0] <= b.t_sent:
                        self.last[vid] = (b.t_sent, state, target)
                continue
            self.tracks.update(b.t_sent, b.senders, b.states[:, :6], b.states[:, 6], b.target_lane)

    def estimates(self, t: float, prune: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame estimates at ``t`` of every live track: (ids, states (n, 7), intents).

        ``prune=False`` skips silent tracks without dropping them, so that a look between
        decisions (the car-following loop's) leaves the tracks as they were."""
        if not prune:
            # a look between decisions (car following, the planner, the observation)
            # changes nothing, so one per simulation step serves them all
            if self._looked is not None and self._looked[0] == t:
                return self._looked[1]
            result = self._estimates(t, prune=False)
            for a in result:
                a.flags.writeable = False  # shared by every look of this step
            self._looked = (t, result)
            return result
        self._looked = None
        return self._estimates(t, prune=True)

    def _estimates(self, t: float, prune: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        max_age = self.config["max_track_age_s"]
        if self.mode != "raw":
            ids, states, intents = self.tracks.live(t, max_age, prune)
            if self.mode == "onboard":
                intents[:] = 0.0  # onboard sensors cannot read intentions
            return ids, states, intents
        ids, rows, intents = [], [], []
        for vid, (ts, state, intent) in list(self.last.items()):
            if t - ts > max_age:
                if prune:
                    del self.last[vid]
                continue
            ids.append(vid)
            rows.append(state)
            intents.append(intent - state[6])
        if not len(ids):
            return np.zeros(0, dtype=int), np.zeros((0, N_STATE)), np.zeros(0)
        return np.asarray(ids), np.asarray(rows, dtype=float), np.asarray(intents, dtype=float)

    def view(self, t: float, ego_xy: np.ndarray) -> dict[str, np.ndarray]:
        """The tracks at ``t`` as car following and the planner read them: x and y
        relative to the ego, lane id, the lane each announces over V2V (its target lane)
        and speed (read-only arrays, one entry per track)."""
        _, states, intents = self.estimates(t, prune=False)
        rel_x, rel_y, lane, announced, speed = _relative(
            states, intents, float(ego_xy[0]), float(ego_xy[1])
        )
        view = {"rel_x": rel_x, "rel_y": rel_y, "lane": lane, "announced": announced,
                "speed": speed}  # fmt: skip
        for a in view.values():
            a.flags.writeable = False
        return view

    def observe(
        self, t: float, ego_state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The N nearest tracked vehicles, positions relative to the ego.

        Returns ``(vehicles (N, 7), mask (N,), intentions (N,), ids (N,))``; padding rows are
        zero with mask 0 and id -1. Velocities and accelerations stay absolute.
        """
        ids, states, intents = self.estimates(t)
        out = np.zeros((self.n, N_STATE), dtype=np.float32)
        mask = np.zeros(self.n, dtype=np.float32)
        intent_out = np.zeros(self.n, dtype=np.float32)
        id_out = np.full(self.n, -1, dtype=np.int64)
        if len(ids):
            rel = states.copy()
            rel[:, 0] -= ego_state[0]
            rel[:, 1] -= ego_state[1]
            order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[: self.n]
            k = len(order)
            out[:k] = rel[order]
            mask[:k] = 1.0
            intent_out[:k] = intents[order]
            id_out[:k] = ids[order]
        return out, mask, intent_out, id_out


@njit(cache=True)
def _relative(states, intents, ego_x, ego_y):
    """Sensor.view's positions relative to the ego, its lanes (lane ids are whole
    numbers, so rounding them is exact) and speeds (libm's hypot, as numpy's)."""
    n = len(states)
    rel_x, rel_y, speed = np.empty(n), np.empty(n), np.empty(n)
    lane, announced = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for i in range(n):
        rel_x[i] = states[i, 0] - ego_x
        rel_y[i] = states[i, 1] - ego_y
        lane[i] = round(states[i, 6])
        announced[i] = lane[i] + round(intents[i])
        speed[i] = np.hypot(states[i, 2], states[i, 3])
    return rel_x, rel_y, lane, announced, speed
