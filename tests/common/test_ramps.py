"""The minimum-jerk ramp and the time it needs within an acceleration limit."""

from __future__ import annotations

import numpy as np

from stair_grasp.common.ramps import minimum_jerk, minimum_jerk_time


def test_the_ramp_goes_from_0_to_1_at_rest() -> None:
    u = np.linspace(0.0, 1.0, 1001)
    r = minimum_jerk(u)
    assert r[0] == 0.0 and r[-1] == 1.0 and np.all(np.diff(r) >= 0)
    v = np.gradient(r, u)
    assert abs(v[0]) < 1e-3 and abs(v[-1]) < 1e-3


def test_the_shortest_time_keeps_the_peak_acceleration_at_the_limit() -> None:
    distance, limit = np.array([0.2, -0.05, 0.0]), np.array([1.0, 0.5, 1.0])
    T = minimum_jerk_time(distance, limit)
    t = np.linspace(0.0, T, 20001)
    q = np.outer(minimum_jerk(t / T), distance)
    a = np.abs(np.gradient(np.gradient(q, t, axis=0), t, axis=0)).max(axis=0)
    # the joint that needs the longest ramp peaks at its limit, the others below theirs
    np.testing.assert_allclose(a[0], limit[0], rtol=0.01)
    assert a[1] < limit[1] and a[2] == 0.0
