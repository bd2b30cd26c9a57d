"""A discrete PID loop, run at the simulation rate.

A loop's gains, limits and state are one small array, so that the ego's compiled
controller (:func:`rampbench.vehicle.ego.ego_controls`) steps its two loops with the
same :func:`pid_step` that :class:`PID` calls.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# the columns of a loop's array: gains, limits, then its state
KP, KI, KD, INTEGRAL_LIMIT, LOW, HIGH, INTEGRAL, PREVIOUS, HAS_PREVIOUS = range(9)


@njit(cache=True)
def pid_step(loop: np.ndarray, error: float, dt: float) -> float:
    """``u = kp e + ki ∫e + kd de/dt`` with integral anti-windup and output clipping;
    updates the loop's state in place."""
    limit = loop[INTEGRAL_LIMIT]
    integral = min(max(loop[INTEGRAL] + error * dt, -limit), limit)
    loop[INTEGRAL] = integral
    derivative = 0.0 if loop[HAS_PREVIOUS] == 0.0 else (error - loop[PREVIOUS]) / dt
    loop[PREVIOUS] = error
    loop[HAS_PREVIOUS] = 1.0
    u = loop[KP] * error + loop[KI] * integral + loop[KD] * derivative
    return min(max(u, loop[LOW]), loop[HIGH])


class PID:
    """``u = kp e + ki ∫e + kd de/dt``, with integral anti-windup and output clipping."""

    def __init__(
        self,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        integral_limit: float = float("inf"),
        output_limit: tuple[float, float] = (-float("inf"), float("inf")),
    ) -> None:
        lo, hi = output_limit
        self.loop = np.array([kp, ki, kd, integral_limit, lo, hi, 0.0, 0.0, 0.0])

    @property
    def integral(self) -> float:
        return float(self.loop[INTEGRAL])

    def reset(self) -> None:
        self.loop[INTEGRAL:] = 0.0

    def __call__(self, error: float, dt: float) -> float:
        return pid_step(self.loop, float(error), float(dt))
