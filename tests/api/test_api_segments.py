"""The plan's segments as the executive runs them: split by name, started where the arm is."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.api.errors import JobAbortedError
from stair_grasp.api.segments import (
    catch_up_time,
    index_after,
    off_plan,
    split,
    start_where_the_arm_is,
)
from stair_grasp.common.ramps import minimum_jerk
from stair_grasp.common.robot import params
from stair_grasp.schemas import TrajectorySegment

NAMES = ("pre_grasp", "approach", "lift", "place", "retreat", "return")


def _named(name: str) -> TrajectorySegment:
    return TrajectorySegment(name=name, times=np.array([0.0, 1.0]), positions=np.zeros((2, 7)))


def test_the_plan_splits_at_the_lift_and_the_place() -> None:
    parts = split([_named(n) for n in NAMES])
    assert [[seg.name for seg in part] for part in parts] == [
        ["pre_grasp", "approach"],
        ["lift"],
        ["place"],
        ["retreat", "return"],
    ]
    assert index_after(parts[3], "retreat") == 1 and index_after(parts[3], "hover") == 0
    with pytest.raises(JobAbortedError, match="no place segment"):
        split([_named(n) for n in NAMES[:3]])


def _segment(times: list[float], positions: np.ndarray) -> TrajectorySegment:
    return TrajectorySegment(name="lift", times=np.array(times), positions=positions)


def test_a_segment_starts_at_the_arm_within_the_tolerance() -> None:
    seg = _segment([0.0, 1.0], np.array([np.zeros(7), np.ones(7)]))
    q = np.full(7, 0.05)
    np.testing.assert_allclose(start_where_the_arm_is(seg, q, 0.1), [q, np.ones(7)])
    # farther off and no fade: the plan as it is, for the driver to refuse
    np.testing.assert_allclose(start_where_the_arm_is(seg, 3 * q, 0.1), seg.positions)


def test_a_small_offset_is_made_up_soon_within_the_acceleration_limits() -> None:
    # A 3 s move of 0.5 rad per joint (minimum jerk), sampled every 20 ms as the planner does;
    # the arm holds 3 mrad off its start.
    times = np.arange(0.0, 3.0 + 1e-9, 0.02)
    plan = np.outer(minimum_jerk(times / 3.0), np.full(7, 0.5))
    q = plan[0] + 0.003
    sent = start_where_the_arm_is(_segment(list(times), plan), q, 0.1)
    np.testing.assert_allclose(sent[0], q)
    ramp = catch_up_time(q - plan[0])
    assert 0.2 <= ramp < 0.5
    np.testing.assert_allclose(sent[times >= ramp], plan[times >= ramp], atol=1e-12)
    # a step to the plan's second sample would take ~7 rad/s^2: the ramp stays within the limits
    acceleration = np.diff(sent, 2, axis=0) / 0.02**2
    assert np.all(np.abs(acceleration) <= params.WAM_MAX_ACCELERATION)


def test_a_larger_offset_fades_out_smoothly_over_the_segment() -> None:
    times = np.linspace(0.0, 2.0, 21)
    plan = np.outer(times, np.full(7, 0.5))  # within every joint's limits
    q = plan[0] + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0])  # the wrist pushed 0.2 rad
    sent = start_where_the_arm_is(_segment(list(times), plan), q, 0.1, 0.3)
    np.testing.assert_allclose(sent[0], q)
    np.testing.assert_allclose(sent[-1], plan[-1])
    offset = (sent - plan)[:, 5]
    assert np.all(np.diff(offset) <= 1e-12)  # shrinks monotonically
    # no step in velocity at either end: the first and last steps follow the plan's
    np.testing.assert_allclose(np.diff(sent[:2], axis=0), np.diff(plan[:2], axis=0), atol=2e-3)
    np.testing.assert_allclose(np.diff(sent[-2:], axis=0), np.diff(plan[-2:], axis=0), atol=2e-3)
    # beyond the fade's tolerance: the plan as it is
    far = plan[0] + 0.4
    np.testing.assert_allclose(
        start_where_the_arm_is(_segment(list(times), plan), far, 0.1, 0.3), plan
    )


def test_an_offset_does_not_push_a_plan_along_a_limit_past_it() -> None:
    # the arm rests at home a hair past J4's upper limit; the plan runs along the limit
    limit = params.WAM_UPPER[3]
    q = params.WAM_HOME.copy()
    q[3] = limit + 2e-4
    plan = np.repeat(params.WAM_HOME[None], 5, axis=0)
    plan[:, 0] = np.linspace(0.0, 0.4, 5)  # J1 turns; J4 stays on its limit
    sent = start_where_the_arm_is(_segment([0.0, 0.5, 1.0, 1.5, 2.0], plan), q, 0.1)
    np.testing.assert_allclose(sent[0], q)
    assert sent[:, 3].max() <= q[3] and sent[-1, 3] == pytest.approx(limit)
    # and an arm inside the limits never gets a waypoint outside them
    q[3] = limit - 2e-4
    q[1] = params.WAM_LOWER[1] - 1e-4  # J2 a hair below its lower limit
    sent = start_where_the_arm_is(_segment([0.0, 0.5, 1.0, 1.5, 2.0], plan), q, 0.1)
    assert sent[:, 3].max() <= limit and sent[:, 1].min() >= q[1]


def test_off_plan_names_the_joint_farthest_from_the_start() -> None:
    seg = _segment([0.0, 1.0], np.zeros((2, 7)))
    assert off_plan(seg, np.full(7, 0.3), 0.3) is None
    q = np.array([0.1, 0.0, 0.0, 0.0, 0.0, -0.319, 0.0])
    reason = off_plan(seg, q, 0.3)
    assert reason is not None
    assert "0.319 rad from the lift's start at joint 6" in reason and "0.30 rad" in reason
