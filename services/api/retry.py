"""Which grasps a new try may take: none near one that missed already."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.schemas import Grasp


def untried(
    grasps: Sequence[Grasp], tried: Sequence[Grasp], distance: float, angle: float
) -> list[Grasp]:
    """`grasps` without those whose palm is within `distance` (m) and `angle` (rad) of a tried
    grasp's palm: the same grasp, planned again on a scene the miss barely changed."""
    if not tried:
        return list(grasps)
    kept = []
    for g in grasps:
        here = np.asarray(g.palm_pose.position, dtype=float)
        turn = Rotation.from_quat(g.palm_pose.quaternion)
        if not any(
            np.linalg.norm(here - np.asarray(t.palm_pose.position, dtype=float)) <= distance
            and (turn.inv() * Rotation.from_quat(t.palm_pose.quaternion)).magnitude() <= angle
            for t in tried
        ):
            kept.append(g)
    return kept
