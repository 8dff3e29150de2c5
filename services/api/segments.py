"""The motion plan's segments as the executive runs them: split by name, started at the arm."""

from __future__ import annotations

import numpy as np

from stair_grasp.api.errors import JobAbortedError
from stair_grasp.common.ramps import minimum_jerk, minimum_jerk_time
from stair_grasp.common.robot import params
from stair_grasp.schemas import TrajectorySegment
from stair_grasp.schemas.grasp import DESCENT_SEGMENT

Segments = list[TrajectorySegment]

#: The share of the acceleration limits a segment's catch-up ramp may add to the planned motion
#: (the planner times its paths within half of them).
CATCH_UP_ACCELERATION_SHARE = 0.25
#: The shortest catch-up ramp (s): ten samples of the planner's 20 ms.
MIN_CATCH_UP = 0.2


def split(segments: Segments) -> tuple[Segments, Segments, Segments, Segments]:
    """The plan's segments as (to the grasp, lift, set-down, retreat), by the planner's names.

    Those before "lift" bring the palm to the grasp; "lift" (and any up to "place") lifts;
    "place" sets the object down (or a missed grasp's hand back) and those after it retreat.
    """
    names = [seg.name for seg in segments]
    if "lift" not in names:
        raise JobAbortedError(f"the motion plan has no lift segment (segments: {names})")
    cut = names.index("lift")
    if "place" not in names[cut:]:
        raise JobAbortedError(f"the motion plan has no place segment (segments: {names})")
    put = names.index("place", cut)
    return segments[:cut], segments[cut:put], segments[put : put + 1], segments[put + 1 :]


def descent_apart(segments: Segments) -> tuple[Segments, Segments]:
    """The segments to the grasp without a pinch's descent, and the descent (none for a held
    grasp): the palm moves on while the hand closes, so the descent runs with the closing."""
    descent = [seg for seg in segments if seg.name == DESCENT_SEGMENT]
    return [seg for seg in segments if seg.name != DESCENT_SEGMENT], descent


def index_after(segments: Segments, name: str) -> int:
    """The index just after the segment called `name` (0 if there is none)."""
    names = [seg.name for seg in segments]
    return names.index(name) + 1 if name in names else 0


def start_where_the_arm_is(
    segment: TrajectorySegment, q: np.ndarray, tolerance: float, fade_tolerance: float = 0.0
) -> np.ndarray:
    """The segment's waypoints, started at the arm's positions q when they are near the first.

    Within `tolerance` (rad, every joint) the offset q - first is faded out along a minimum-jerk
    ramp over the segment's first `catch_up_time` seconds, short for a small offset. Beyond it,
    within `fade_tolerance`, it is faded out over the whole segment. Either way the waypoints start
    at q and end on the plan. Farther off, the plan is sent as it is (the driver refuses a
    trajectory that does not start at the arm, with a reason).

    No waypoint goes beyond a joint limit farther than the start does (the driver refuses that).

    The first waypoint alone set to q, the arm's few milliradians of hold error became a step
    between two samples 20 ms apart, and the driver slowed the whole segment 2.6-6.5 times to keep
    that step within the acceleration limits.
    """
    positions = np.array(segment.positions, dtype=float)
    offset = np.asarray(q, dtype=float) - positions[0]
    worst = float(np.max(np.abs(offset)))
    times = np.asarray(segment.times, dtype=float) - float(segment.times[0])
    duration = max(float(times[-1]), 1e-9)
    if worst <= tolerance:
        ramp = min(catch_up_time(offset), duration)
    elif worst <= fade_tolerance:
        ramp = duration
    else:
        return positions
    positions += (1.0 - minimum_jerk(np.clip(times / ramp, 0.0, 1.0)))[:, None] * offset
    # a plan along a joint limit plus the offset of an arm resting a hair outside it (the home
    # pose rests on two) would pass the limit: keep to it, as the driver asks, or to the start
    lower = np.minimum(params.WAM_LOWER, positions[0])
    upper = np.maximum(params.WAM_UPPER, positions[0])
    kept: np.ndarray = np.clip(positions, lower, upper)
    return kept


def off_plan(segment: TrajectorySegment, q: np.ndarray, tolerance: float) -> str | None:
    """Why the segment cannot start from the arm at q, more than `tolerance` (rad) from its
    first waypoint at some joint; None when it can."""
    offset = np.abs(np.asarray(q, dtype=float) - np.asarray(segment.positions[0], dtype=float))
    joint = int(np.argmax(offset))
    if offset[joint] <= tolerance:
        return None
    return (
        f"the arm stands {offset[joint]:.3f} rad from the {segment.name}'s start at joint "
        f"{joint + 1}, more than the {tolerance:.2f} rad a segment may start from it"
    )


def catch_up_time(offset: np.ndarray) -> float:
    """How long (s) a minimum-jerk ramp takes to make up `offset` (rad per joint) using no more
    than CATCH_UP_ACCELERATION_SHARE of any joint's acceleration limit (at least MIN_CATCH_UP)."""
    budget = CATCH_UP_ACCELERATION_SHARE * params.WAM_MAX_ACCELERATION
    return max(MIN_CATCH_UP, minimum_jerk_time(offset, budget))
