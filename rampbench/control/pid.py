"""A discrete PID loop, run at the simulation rate."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class PID:
    """``u = kp e + ki ∫e + kd de/dt``, with integral anti-windup and output clipping."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    integral_limit: float = float("inf")
    output_limit: tuple[float, float] = (-float("inf"), float("inf"))
    _integral: float = field(default=0.0, init=False)
    _previous: float | None = field(default=None, init=False)

    def reset(self) -> None:
        self._integral = 0.0
        self._previous = None

    def __call__(self, error: float, dt: float) -> float:
        self._integral = min(
            max(self._integral + error * dt, -self.integral_limit), self.integral_limit
        )
        derivative = 0.0 if self._previous is None else (error - self._previous) / dt
        self._previous = error
        u = self.kp * error + self.ki * self._integral + self.kd * derivative
        lo, hi = self.output_limit
        return min(max(u, lo), hi)
