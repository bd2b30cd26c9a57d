"""One filterpy Kalman filter per tracked vehicle, constant-acceleration model."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from filterpy.kalman import KalmanFilter

# Filter state order: [x, vx, ax, y, vy, ay]; messages come as [x, y, vx, vy, ax, ay].
_MEAS_TO_STATE = np.array([0, 3, 1, 4, 2, 5])
_H = np.eye(6)[_MEAS_TO_STATE]  # z = H x, z in message order


@lru_cache(maxsize=64)
def _transition(dt: float, jerk_std: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) for a time step: constant acceleration, white-noise jerk per axis."""
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    g = np.array([[dt**3 / 6], [dt**2 / 2], [dt]])
    q = (g @ g.T) * jerk_std**2
    F = np.zeros((6, 6))
    Q = np.zeros((6, 6))
    for k in (0, 3):
        F[k : k + 3, k : k + 3] = f
        Q[k : k + 3, k : k + 3] = q
    return F, Q


class Track:
    """A vehicle's filter, its clock and its last intention."""

    def __init__(
        self, t: float, z: np.ndarray, sigma: np.ndarray, jerk_std: float, lane: float
    ) -> None:
        self.kf = KalmanFilter(dim_x=6, dim_z=6)
        self.kf.H = _H
        self.kf.R = np.diag(np.maximum(sigma, 1e-3) ** 2)
        self.kf.x = (_H.T @ z).reshape(6, 1)
        self.kf.P = _H.T @ self.kf.R @ _H
        self.jerk_std = jerk_std
        self.t = t
        self.t_last_message = t
        self.lane = lane
        self.target_lane = lane

    def _advance(self, t: float) -> None:
        dt = round(t - self.t, 6)
        if dt > 0:
            F, Q = _transition(dt, self.jerk_std)
            self.kf.predict(F=F, Q=Q)
            self.t = t

    def update(self, t: float, z: np.ndarray, lane: float, target_lane: float) -> None:
        """Predict to the message's send time, then correct with it (an older message than
        the filter's clock is dropped: it carries nothing new)."""
        if t < self.t - 1e-9:
            return
        self._advance(t)
        self.kf.update(z)
        self.t_last_message = t
        self.lane = lane
        self.target_lane = target_lane

    def state_at(self, t: float) -> np.ndarray:
        """State [x, y, vx, vy, ax, ay] predicted to time ``t`` (the filter is unchanged):
        this is what carries a track through lost and late packets."""
        dt = round(t - self.t, 6)
        x = self.kf.x[:, 0]
        if dt > 0:
            F, _ = _transition(dt, self.jerk_std)
            x = F @ x
        return _H @ x
