"""highway-env's scalar helpers (``highway_env.utils``) as numba functions, for the
kernels that port its code: the traffic core (``traffic/kernels.py``) and the
ego's controller (``vehicle/ego.py``)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def clip(x, lo, hi):
    """``np.clip`` of one scalar."""
    return lo if x < lo else hi if x > hi else x


@njit(cache=True)
def not_zero(x, eps=1e-2):
    """utils.not_zero."""
    if abs(x) > eps:
        return x
    if x >= 0:
        return eps
    return -eps


@njit(cache=True)
def wrap_to_pi(x):
    """utils.wrap_to_pi."""
    return ((x + np.pi) % (2 * np.pi)) - np.pi
