"""The motion plan's segments as the executive runs them: split by name, started at the arm."""

from __future__ import annotations

import numpy as np

from stair_grasp.api.errors import JobAbortedError
from stair_grasp.common.ramps import minimum_jerk
from stair_grasp.schemas import TrajectorySegment

Segments = list[TrajectorySegment]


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


def index_after(segments: Segments, name: str) -> int:
    """The index just after the segment called `name` (0 if there is none)."""
    names = [seg.name for seg in segments]
    return names.index(name) + 1 if name in names else 0


def start_where_the_arm_is(
    segment: TrajectorySegment, q: np.ndarray, tolerance: float, fade_tolerance: float = 0.0
) -> np.ndarray:
    """The segment's waypoints, started at the arm's positions q when they are near the first.

    Within `tolerance` (rad, every joint) the first waypoint becomes q and the driver's
    interpolation absorbs the step. Beyond it, within `fade_tolerance`, the offset q - first is
    added to every waypoint and faded out along a minimum-jerk ramp over the segment's time: it
    starts at q and ends on the plan. Farther off, the plan is sent as it is (the driver refuses a
    trajectory that does not start at the arm, with a reason).
    """
    positions = np.array(segment.positions, dtype=float)
    offset = np.asarray(q, dtype=float) - positions[0]
    worst = float(np.max(np.abs(offset)))
    if worst <= tolerance:
        positions[0] = q
    elif worst <= fade_tolerance:
        times = np.asarray(segment.times, dtype=float)
        u = (times - times[0]) / max(float(times[-1] - times[0]), 1e-9)
        positions += (1.0 - minimum_jerk(u))[:, None] * offset
    return positions
