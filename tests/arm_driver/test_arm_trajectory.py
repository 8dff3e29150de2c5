"""Quintic trajectories through waypoints, slowed to the velocity and acceleration limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stair_grasp.arm_driver.errors import TrajectoryError
from stair_grasp.arm_driver.trajectory import knot_velocities, minimum_time, plan

VMAX = np.full(2, 1.0)
AMAX = np.full(2, 2.0)


def test_passes_through_waypoints_with_zero_end_velocity() -> None:
    times = np.array([0.0, 2.0, 4.0, 6.0])
    pos = np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.1], [1.2, 0.0]])
    traj = plan(times, pos, VMAX, AMAX)
    assert traj.scale == 1.0
    for t, p in zip(times, pos, strict=True):
        q, _, _ = traj.sample(t)
        assert np.allclose(q, p)
    assert np.allclose(traj.sample(0.0)[1], 0) and np.allclose(traj.sample(6.0)[1], 0)
    assert np.allclose(traj.sample(99.0)[0], pos[-1])  # clamped past the end


def test_dense_samples_of_a_trapezoid_within_limits_are_not_slowed() -> None:
    """What the planner sends: a trapezoid (at half the acceleration limit) sampled every 20 ms."""
    a, v, dt = 1.0, 0.8, 0.02  # joint 0: ramp at a, cruise at v, ramp down
    t = np.arange(0.0, 3.0 + dt / 2, dt)
    ramp = v / a
    speed = np.minimum.reduce([a * t, np.full_like(t, v), a * (t[-1] - t)])
    q0 = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    pos = np.stack([q0, -0.5 * q0], axis=1)
    traj = plan(t, pos, VMAX, AMAX)
    assert traj.scale == 1.0
    mid = float(t[len(t) // 2])
    assert traj.sample(mid)[1][0] == pytest.approx(v, abs=0.01)
    assert traj.sample(ramp / 2)[2][0] == pytest.approx(a, abs=0.15)


def test_knot_velocity_is_zero_where_the_slope_changes_sign() -> None:
    v = knot_velocities(np.array([0.0, 1.0, 2.0]), np.array([[0.0], [1.0], [0.0]]))
    assert np.allclose(v, 0)
    v = knot_velocities(np.array([0.0, 1.0, 2.0]), np.array([[0.0], [1.0], [3.0]]))
    assert v[1, 0] == pytest.approx(1.5)


def test_too_fast_a_request_is_slowed_to_the_limits() -> None:
    traj = plan(np.array([0.0, 0.1]), np.array([[0.0, 0.0], [1.0, -1.0]]), VMAX, AMAX)
    assert traj.scale > 1
    _, vel, acc = traj.dense()
    assert np.abs(vel).max() <= 1.0 + 1e-6 and np.abs(acc).max() <= 2.0 + 1e-6
    fastest = minimum_time(np.zeros(2), np.ones(2), VMAX, AMAX)
    _, vel, acc = fastest.dense()
    assert max(np.abs(vel).max() / 1.0, np.abs(acc).max() / 2.0) == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize(
    ("times", "pos"),
    [
        ([0.0], [[0.0, 0.0]]),
        ([0.0, 0.0], [[0.0, 0.0], [1.0, 1.0]]),
        ([0.5, 1.0], [[0.0, 0.0], [1.0, 1.0]]),
        ([0.0, 1.0], [[0.0, np.nan], [1.0, 1.0]]),
        ([0.0, 1.0, 2.0], [[0.0, 0.0], [1.0, 1.0]]),
    ],
)
def test_bad_trajectories_raise(times: list[float], pos: list[list[float]]) -> None:
    with pytest.raises(TrajectoryError):
        plan(np.array(times), np.array(pos), VMAX, AMAX)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.05, 2.0), min_size=1, max_size=4),
    st.lists(st.floats(-2.0, 2.0), min_size=10, max_size=10),
)
def test_planned_trajectories_respect_limits(gaps: list[float], values: list[float]) -> None:
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    pos = np.array(values[: 2 * len(times)]).reshape(-1, 2)[: len(times)]
    if len(pos) < len(times):
        return
    traj = plan(times, pos, VMAX, AMAX)
    _, vel, acc = traj.dense()
    assert np.abs(vel).max() <= 1.0 + 1e-6 and np.abs(acc).max() <= 2.0 + 1e-6
    assert np.allclose(traj.sample(traj.duration)[0], pos[-1])
