"""Which grasps a new try may take."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.api.retry import untried
from stair_grasp.schemas import Grasp, Pose


def grasp(rank: int, x: float, yaw_deg: float = 0.0) -> Grasp:
    quat = Rotation.from_euler("z", yaw_deg, degrees=True).as_quat()
    pose = Pose(position=np.array([x, 0.0, 0.1]), quaternion=quat)
    return Grasp(rank=rank, score=0.5, palm_pose=pose, spread=0.0, preshape=0.5, joints=None)


def test_nothing_tried_keeps_every_grasp() -> None:
    grasps = [grasp(1, 0.5), grasp(2, 0.6)]
    assert untried(grasps, [], 0.02, 0.35) == grasps


def test_a_grasp_near_one_tried_in_place_and_turn_is_dropped() -> None:
    missed = grasp(1, 0.5)
    again = [
        grasp(1, 0.51, 10.0),  # 1 cm and 10 degrees off: the same grasp
        grasp(2, 0.55),  # 5 cm away
        grasp(3, 0.5, 40.0),  # the same place, turned 40 degrees
    ]
    assert [g.rank for g in untried(again, [missed], 0.02, 0.35)] == [2, 3]


def test_every_tried_grasp_counts() -> None:
    tried = [grasp(1, 0.5), grasp(2, 0.6)]
    assert [g.rank for g in untried([grasp(1, 0.6), grasp(2, 0.7)], tried, 0.02, 0.35)] == [2]
