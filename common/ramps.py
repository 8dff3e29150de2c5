"""Smooth ramps shared by the services that shape motions in time."""

from __future__ import annotations

import numpy as np


def minimum_jerk(u: float | np.ndarray) -> np.ndarray:
    """The minimum-jerk ramp from 0 (u = 0) to 1 (u = 1), elementwise: no step in velocity or
    acceleration at either end."""
    v = np.asarray(u, dtype=float)
    ramp: np.ndarray = v * v * v * (10.0 - 15.0 * v + 6.0 * v * v)
    return ramp


#: A minimum-jerk ramp over distance d and time T peaks at this times d / T^2 (10 / sqrt(3)).
PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)


def minimum_jerk_time(distance: float | np.ndarray, max_acceleration: float | np.ndarray) -> float:
    """The shortest time over which minimum-jerk ramps cover `distance` (elementwise, e.g. per
    joint) with every acceleration within `max_acceleration`."""
    need = np.sqrt(PEAK_ACCELERATION * np.abs(distance) / np.asarray(max_acceleration, float))
    return float(np.max(need))
