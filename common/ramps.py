"""Smooth ramps shared by the services that shape motions in time."""

from __future__ import annotations

import numpy as np


def minimum_jerk(u: float | np.ndarray) -> np.ndarray:
    """The minimum-jerk ramp from 0 (u = 0) to 1 (u = 1), elementwise: no step in velocity or
    acceleration at either end."""
    v = np.asarray(u, dtype=float)
    ramp: np.ndarray = v * v * v * (10.0 - 15.0 * v + 6.0 * v * v)
    return ramp
