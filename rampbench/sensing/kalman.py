"""Constant-acceleration Kalman filters of the tracked vehicles.

:class:`KalmanBank` (the default, ``sensing.filter = "batched"``) holds every track's
state and covariance in arrays and predicts / corrects all tracks of one V2V broadcast
at once; :class:`FilterpyBank` keeps one filterpy ``KalmanFilter`` per vehicle, the
reference the batched filters are tested against (equal within 1e-9). Both take the
same calls from :class:`rampbench.sensing.sensor.Sensor`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from filterpy.kalman import KalmanFilter
from numba import njit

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


FILTERS = ("batched", "filterpy")


class FilterpyBank:
    """One :class:`Track` (filterpy) per vehicle."""

    def __init__(self, sigma: np.ndarray, jerk_std: float) -> None:
        self.sigma = sigma
        self.jerk_std = jerk_std
        self.tracks: dict[int, Track] = {}

    def update(self, t: float, ids, z: np.ndarray, lanes, targets) -> None:
        """Messages sent at ``t``: row i of ``z`` ([x, y, vx, vy, ax, ay]) from ``ids[i]``."""
        for vid, zi, lane, target in zip(ids, z, lanes, targets, strict=True):
            track = self.tracks.get(vid)
            if track is None:
                track = Track(t, zi, self.sigma, self.jerk_std, lane)
                track.target_lane = target
                self.tracks[vid] = track
            else:
                track.update(t, zi, lane, target)

    def live(self, t: float, max_age: float, prune: bool):
        """(ids, states [x, y, vx, vy, ax, ay, lane] at ``t``, intentions: target lane
        minus lane) of the tracks heard from within ``max_age`` (``prune``: drop the
        others)."""
        ids, rows, intents = [], [], []
        for vid, track in list(self.tracks.items()):
            if t - track.t_last_message > max_age:
                if prune:
                    del self.tracks[vid]
                continue
            ids.append(vid)
            rows.append(np.append(track.state_at(t), track.lane))
            intents.append(float(track.target_lane) - float(track.lane))
        return (np.asarray(ids, dtype=np.int64), np.asarray(rows, dtype=float).reshape(-1, 7),
                np.asarray(intents, dtype=float))  # fmt: skip

    def last_message(self, vid: int) -> float | None:
        track = self.tracks.get(vid)
        return None if track is None else track.t_last_message


@njit(cache=True)
def _transition_into(F, Q, dt, jerk_std):
    """F and Q of :func:`_transition` for one time step, written into ``F`` and ``Q``."""
    F[:] = 0.0
    Q[:] = 0.0
    g = (dt**3 / 6, dt**2 / 2, dt)
    for k in (0, 3):
        for i in range(3):
            F[k + i, k + i] = 1.0
            for j in range(3):
                Q[k + i, k + j] = (g[i] * g[j]) * jerk_std**2
        F[k, k + 1] = dt
        F[k + 1, k + 2] = dt
        F[k, k + 2] = 0.5 * dt * dt


@njit(cache=True, fastmath={"contract"})
def _product(a, b, out, b_transposed):
    """``out = a @ b`` (or ``a @ b.T``) for 6 x 6 matrices, each entry one fused
    multiply-add chain in k order: how OpenBLAS's dgemm forms these products (the BLAS
    numba calls for ``@``), so the values are those of ``@`` to the bit, without a BLAS
    call and a fresh array per product. ``contract`` lets LLVM fuse ``s + x * y``."""
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += a[i, k] * (b[j, k] if b_transposed else b[k, j])
            out[i, j] = s


@njit(cache=True, fastmath={"contract"})
def _fused(a, b, c):
    """``a * b + c`` with one rounding (``contract`` lets LLVM fuse it)."""
    return a * b + c


@njit(cache=True)
def _matvec(a, v, out):
    """``out = a @ v`` for a 6 x 6 matrix: the sums of OpenBLAS's dgemv for a length-6
    dot product (the first four products summed pairwise across vector lanes, the last
    two in one fused multiply-add), so the values are those of ``@`` to the bit."""
    for i in range(6):
        p0, p1, p2, p3 = a[i, 0] * v[0], a[i, 1] * v[1], a[i, 2] * v[2], a[i, 3] * v[3]
        out[i] = ((p0 + p2) + (p1 + p3)) + _fused(a[i, 4], v[4], a[i, 5] * v[5])


@njit(cache=True)
def _predict_update(x, P, clock, rows, t, z, R, perm, jerk_std):
    """Track._advance to ``t``, then filterpy's KalmanFilter.update (Joseph form), for
    the tracks ``rows`` with measurements ``z`` ([x, y, vx, vy, ax, ay] rows)."""
    # H = eye[perm] and R is diagonal, so the products with H (H x, P Hᵀ, H P Hᵀ, K H)
    # and K R are index permutations and column scalings, written as such: each output
    # is one product by 1 (or R's diagonal) plus exact zeros in the matrix form, so the
    # values are the same to the bit, at a third fewer BLAS calls. The products are
    # :func:`_product`'s and :func:`_matvec`'s (the same bits as ``@``, without a BLAS
    # call each); the inverse stays LAPACK's.
    F = np.empty((6, 6))
    Q = np.empty((6, 6))
    eye = np.eye(6)
    y = np.empty(6)
    PHT = np.empty((6, 6))
    S = np.empty((6, 6))
    KR = np.empty((6, 6))
    K = np.empty((6, 6))
    left = np.empty((6, 6))
    right = np.empty((6, 6))
    noise = np.empty((6, 6))
    moved = np.empty(6)
    for n in range(len(rows)):
        r = rows[n]
        dt = np.round(t - clock[r], 6)
        if dt > 0:
            _transition_into(F, Q, dt, jerk_std)
            _matvec(F, x[r], moved)
            x[r] = moved
            _product(F, P[r], left, False)
            _product(left, F, right, True)
            P[r] = right + Q
            clock[r] = t
        xr, Pr = x[r], P[r]
        for i in range(6):
            y[i] = z[n, i] - xr[perm[i]]  # z - H x
            for j in range(6):
                PHT[i, j] = Pr[i, perm[j]]  # P Hᵀ
                S[i, j] = Pr[perm[i], perm[j]] + R[i, j]  # H P Hᵀ + R
        _product(PHT, np.linalg.inv(S), K, False)
        _matvec(K, y, moved)
        x[r] = xr + moved
        I_KH = eye.copy()
        for i in range(6):
            for j in range(6):
                I_KH[i, perm[j]] -= K[i, j]  # I - K H
                KR[i, j] = K[i, j] * R[j, j]  # K R
        _product(I_KH, Pr, left, False)
        _product(left, I_KH, right, True)
        _product(KR, K, noise, True)
        P[r] = right + noise


@njit(cache=True)
def _correct(x, P, clock, t_last, lane, target, found, t, z, lanes, targets, R, perm, jerk_std):
    """KalmanBank.update for the messages of known tracks (``found``: each message's
    track row, -1 for a new one): an older message than the track's clock is dropped;
    the others predict and correct their tracks (:func:`_predict_update`) and set their
    clocks of the last message, lanes and target lanes."""
    keep = np.flatnonzero((found >= 0) & ~(t < clock[np.maximum(found, 0)] - 1e-9))
    if len(keep) == 0:
        return
    rows = found[keep]
    _predict_update(x, P, clock, rows, t, z[keep], R, perm, jerk_std)
    for n in range(len(keep)):
        r = rows[n]
        t_last[r] = t
        lane[r] = lanes[keep[n]]
        target[r] = targets[keep[n]]


@njit(cache=True)
def _predicted(x, clock, rows, t, jerk_std):
    """Track.state_at for the tracks ``rows`` (filter state order)."""
    out = np.empty((len(rows), 6))
    F = np.empty((6, 6))
    Q = np.empty((6, 6))
    for n in range(len(rows)):
        r = rows[n]
        dt = np.round(t - clock[r], 6)
        if dt > 0:
            _transition_into(F, Q, dt, jerk_std)
            _matvec(F, x[r], out[n])
        else:
            out[n] = x[r]
    return out


@njit(cache=True)
def _live(x, clock, lane, target, t_last, ids, n, t, max_age, jerk_std, perm):
    """KalmanBank.live: the tracks among the first ``n`` heard from within ``max_age``,
    :func:`_predicted` to ``t`` in message order ``[x, y, vx, vy, ax, ay]`` and the
    lane, and their intentions."""
    rows = np.flatnonzero(~(t - t_last[:n] > max_age))
    predicted = _predicted(x, clock, rows, t, jerk_std)
    states = np.empty((len(rows), 7))
    intents = np.empty(len(rows))
    for k in range(len(rows)):
        r = rows[k]
        for j in range(6):
            states[k, j] = predicted[k, perm[j]]
        states[k, 6] = lane[r]
        intents[k] = target[r] - lane[r]
    return ids[rows], states, intents


class KalmanBank:
    """All tracks' filters in arrays: filterpy's predict and (Joseph-form) update for
    the vehicles of one broadcast in one compiled call."""

    def __init__(self, sigma: np.ndarray, jerk_std: float) -> None:
        self.jerk_std = jerk_std
        self.R = np.diag(np.maximum(sigma, 1e-3) ** 2)
        self.P0 = _H.T @ self.R @ _H
        self.row: dict[int, int] = {}  # vehicle id -> row
        cap = 8
        self.ids = np.zeros(cap, dtype=np.int64)
        self.x = np.zeros((cap, 6))
        self.P = np.zeros((cap, 6, 6))
        self.t = np.zeros(cap)
        self.t_last = np.zeros(cap)
        self.lane = np.zeros(cap)
        self.target = np.zeros(cap)
        self.n = 0

    def _grow(self) -> None:
        for name in ("ids", "x", "P", "t", "t_last", "lane", "target"):
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, np.zeros_like(a)]))

    def _add(self, vid: int, t: float, z: np.ndarray, lane: float, target: float) -> None:
        if self.n == len(self.ids):
            self._grow()
        r = self.n
        self.row[vid] = r
        self.ids[r], self.t[r], self.t_last[r] = vid, t, t
        self.x[r] = _H.T @ z
        self.P[r] = self.P0
        self.lane[r], self.target[r] = lane, target
        self.n += 1

    def update(self, t: float, ids, z: np.ndarray, lanes, targets) -> None:
        """Messages sent at ``t``: row i of ``z`` ([x, y, vx, vy, ax, ay]) from ``ids[i]``."""
        row = self.row
        found = np.array([row.get(vid, -1) for vid in np.asarray(ids).tolist()], dtype=np.int64)
        for i in np.flatnonzero(found < 0).tolist():
            self._add(int(ids[i]), t, z[i], lanes[i], targets[i])
        _correct(self.x, self.P, self.t, self.t_last, self.lane, self.target, found, float(t),
                 np.asarray(z, dtype=float), np.asarray(lanes, dtype=float),
                 np.asarray(targets, dtype=float), self.R, _MEAS_TO_STATE,
                 float(self.jerk_std))  # fmt: skip

    def live(self, t: float, max_age: float, prune: bool):
        """FilterpyBank.live, in one compiled call (and one more to prune)."""
        if prune:
            live = ~(t - self.t_last[: self.n] > max_age)
            if not live.all():
                self._keep(live)
        return _live(self.x, self.t, self.lane, self.target, self.t_last, self.ids, self.n,
                     float(t), float(max_age), float(self.jerk_std), _MEAS_TO_STATE)  # fmt: skip

    def _keep(self, keep: np.ndarray) -> None:
        rows = np.flatnonzero(keep)
        m = len(rows)
        for name in ("ids", "x", "P", "t", "t_last", "lane", "target"):
            a = getattr(self, name)
            a[:m] = a[rows]
        self.n = m
        self.row = {int(vid): r for r, vid in enumerate(self.ids[:m])}

    def last_message(self, vid: int) -> float | None:
        r = self.row.get(vid)
        return None if r is None else float(self.t_last[r])
