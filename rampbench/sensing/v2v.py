"""The V2V channel: vehicles within range broadcast noisy state messages that arrive late
or not at all."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from rampbench.sensing.truth import TruthFrame


@dataclass(frozen=True)
class Broadcast:
    """The messages of one send slot that got through: sender ids, the send time, each
    sender's measured state row and its lane intention."""

    t_sent: float
    senders: np.ndarray
    states: np.ndarray  # (n, 7): [x, y, vx, vy, ax, ay, lane]
    target_lane: np.ndarray


class V2VChannel:
    """Samples messages from ground truth at ``rate_hz`` with Gaussian noise on position,
    velocity and acceleration, drops each with ``loss_prob`` and delivers the rest after
    ``latency_s``. Everything random comes from the generator passed in (seeded)."""

    def __init__(
        self,
        rng: np.random.Generator,
        range_m: float,
        rate_hz: float,
        latency_s: float,
        loss_prob: float,
        noise_pos: float,
        noise_vel: float,
        noise_acc: float,
    ) -> None:
        self.rng = rng
        self.range_m = range_m
        self.period = 1.0 / rate_hz
        self.latency_s = latency_s
        self.loss_prob = loss_prob
        self.sigma = np.array([noise_pos, noise_pos, noise_vel, noise_vel, noise_acc, noise_acc])
        self._queue: list[tuple[float, Broadcast]] = []
        self._next_send = 0.0

    def reset(self, t0: float = 0.0) -> None:
        self._queue = []
        self._next_send = t0

    def broadcast(self, frame: TruthFrame, ego_xy: np.ndarray) -> None:
        """Let every vehicle in range send its state, if a send slot is due."""
        if frame.t + 1e-9 < self._next_send:
            return
        self._next_send += self.period
        n = len(frame.ids)
        if n == 0:
            return
        dist = np.hypot(frame.states[:, 0] - ego_xy[0], frame.states[:, 1] - ego_xy[1])
        noise = self.rng.normal(size=(n, 6))
        drawn = self.rng.random(n)
        senders, states, target_lane = _messages(
            frame.ids, frame.states, frame.target_lane, dist, self.range_m, noise, self.sigma,
            drawn, self.loss_prob,
        )  # fmt: skip
        if len(senders):
            self._queue.append(
                (frame.t + self.latency_s, Broadcast(frame.t, senders, states, target_lane))
            )

    def deliver(self, t: float) -> list[Broadcast]:
        """Broadcasts that have arrived by time ``t``, in send order."""
        arrived = [b for ta, b in self._queue if ta <= t + 1e-9]
        if arrived:
            self._queue = [(ta, b) for ta, b in self._queue if ta > t + 1e-9]
        return arrived


@njit(cache=True)
def _messages(ids, states, target_lane, dist, range_m, noise, sigma, drawn, loss_prob):
    """The messages that get through: senders within range whose draw is not a loss,
    their states plus noise (``noise`` standard normal, scaled by ``sigma``)."""
    sent = np.flatnonzero((dist <= range_m) & ~(drawn < loss_prob))
    m = len(sent)
    senders = np.empty(m, dtype=np.int64)
    out = np.empty((m, states.shape[1]))
    targets = np.empty(m)
    for k in range(m):
        i = sent[k]
        senders[k] = ids[i]
        targets[k] = target_lane[i]
        out[k] = states[i]
        for j in range(6):
            out[k, j] += noise[i, j] * sigma[j]
    return senders, out, targets
