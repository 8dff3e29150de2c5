"""Time parameterisation: limits kept, monotonic times from 0, stops at corners."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.robot import params
from stair_grasp.grasp_planner.timing import CORNER_ANGLE, time_path, timed_segment
from stair_grasp.schemas import MotionPlan, TrajectorySegment, decode_as, encode


def finite_differences(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    a = np.diff(v, axis=0) / ((dt[1:] + dt[:-1]) / 2)[:, None]
    return v, a


def random_path(rng: np.random.Generator, k: int, smooth: bool) -> np.ndarray:
    if smooth:
        s = np.linspace(0.0, 1.0, k)[:, None]
        return np.sin(s * rng.uniform(0.5, 3.0, 7) + rng.uniform(0, 1, 7)) * rng.uniform(
            0.2, 1.5, 7
        )
    return rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (k, 7)) * 0.5


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("smooth", [False, True])
def test_limits_kept_and_ends_reached(seed: int, smooth: bool) -> None:
    rng = np.random.default_rng(seed)
    w = random_path(rng, int(rng.integers(2, 40)), smooth)
    t, q = time_path(w)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(q[0], w[0], atol=1e-12)
    np.testing.assert_allclose(q[-1], w[-1], atol=1e-12)
    v, a = finite_differences(t, q)
    assert np.all(np.abs(v) <= params.WAM_MAX_VELOCITY * (1 + 1e-6))
    assert np.all(np.abs(a) <= params.WAM_MAX_ACCELERATION * (1 + 1e-6))


def test_long_straight_move_reaches_full_speed_and_is_not_slower_than_needed() -> None:
    w = np.array([np.zeros(7), np.r_[2.0, np.zeros(6)]])
    t, q = time_path(w, dt=0.01)
    v, _ = finite_differences(t, q)
    assert np.max(np.abs(v[:, 0])) == pytest.approx(params.WAM_MAX_VELOCITY[0], rel=0.02)
    # Trapezoid at a/2 tangential budget: 2 rad at 1 rad/s, ramps of 2 s each: 4 s in all.
    assert t[-1] == pytest.approx(2.0 / 1.0 + 1.0 / 0.5, rel=0.01)


def test_the_arm_stops_at_a_corner() -> None:
    corner = np.r_[1.0, np.zeros(6)]
    w = np.array([np.zeros(7), corner, corner + np.r_[0.0, 1.0, np.zeros(5)]])
    t, q = time_path(w)
    k = int(np.argmin(np.linalg.norm(q - corner, axis=1)))
    np.testing.assert_allclose(q[k], corner, atol=1e-12)
    v, _ = finite_differences(t, q)
    assert np.linalg.norm(v[k - 1]) < 0.05 and np.linalg.norm(v[k]) < 0.05


def test_gentle_bends_do_not_stop_the_arm() -> None:
    bend = CORNER_ANGLE / 3
    w = np.array(
        [[0.0] * 7, [0.5, *[0.0] * 6], [0.5 + 0.5 * np.cos(bend), 0.5 * np.sin(bend), *[0.0] * 5]]
    )
    t, q = time_path(w)
    k = int(np.argmin(np.linalg.norm(q - w[1], axis=1)))
    v, _ = finite_differences(t, q)
    assert np.linalg.norm(v[k]) > 0.1


@pytest.mark.parametrize("length", [2e-9, 5e-7])
def test_a_nearly_still_path_ends_where_it_should_in_one_sample(length: float) -> None:
    w = np.array([params.WAM_READY, params.WAM_READY + length / np.sqrt(7)])
    t, q = time_path(w)
    assert len(t) == 2 and t[1] > 0
    np.testing.assert_array_equal(q, w)


def test_a_path_that_does_not_move_holds_for_one_sample() -> None:
    t, q = time_path(np.array([params.WAM_READY, params.WAM_READY]))
    assert len(t) == 2 and t[0] == 0.0 and t[1] > 0
    np.testing.assert_array_equal(q, [params.WAM_READY, params.WAM_READY])


def test_segment_is_a_valid_message() -> None:
    w = np.array([params.WAM_READY, params.WAM_READY + 0.2])
    seg = timed_segment("lift", w)
    assert isinstance(seg, TrajectorySegment) and seg.name == "lift"
    np.testing.assert_array_equal(seg.positions[-1], w[-1])
    back = decode_as(encode(MotionPlan(request_id="r", segments=[seg])), MotionPlan)
    np.testing.assert_array_equal(back.segments[0].times, seg.times)


@pytest.mark.parametrize(
    "waypoints",
    [np.zeros((0, 7)), np.zeros((3, 6)), np.array([[np.nan] * 7, [0.0] * 7]), np.zeros(7)],
)
def test_bad_paths_are_refused(waypoints: np.ndarray) -> None:
    with pytest.raises(ValueError):
        time_path(waypoints)


def test_bad_limits_are_refused() -> None:
    w = np.array([np.zeros(7), np.ones(7)])
    with pytest.raises(ValueError):
        time_path(w, max_velocity=np.zeros(7))
    with pytest.raises(ValueError):
        time_path(w, dt=0.0)
