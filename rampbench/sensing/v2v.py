"""The V2V channel: vehicles within range broadcast noisy state messages that arrive late
or not at all."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rampbench.sensing.truth import TruthFrame


@dataclass(frozen=True)
class Message:
    """One broadcast: sender id, send time, measured state row, lane intention."""

    sender: int
    t_sent: float
    state: np.ndarray
    target_lane: float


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
        self._queue: list[tuple[float, Message]] = []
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
        noise = self.rng.normal(size=(n, 6)) * self.sigma
        lost = self.rng.random(n) < self.loss_prob
        t_arrive = frame.t + self.latency_s
        for i in np.flatnonzero((dist <= self.range_m) & ~lost):
            state = frame.states[i].copy()
            state[:6] += noise[i]
            self._queue.append(
                (t_arrive, Message(int(frame.ids[i]), frame.t, state, float(frame.target_lane[i])))
            )

    def deliver(self, t: float) -> list[Message]:
        """Messages that have arrived by time ``t``, in send order."""
        arrived = [m for ta, m in self._queue if ta <= t + 1e-9]
        self._queue = [(ta, m) for ta, m in self._queue if ta > t + 1e-9]
        return arrived
