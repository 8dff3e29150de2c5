"""How the executive judges a grasp and a lift: finger positions, the weight the arm feels,
and the cloud on the table."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.common.robot import model, params
from stair_grasp.schemas import ArmState, Grasp, Scene

#: How far past the palm surface, along the approach, the object is taken to be.
GRASP_DEPTH = 0.05


def blocked_fingers(hand: np.ndarray, margin: float) -> int:
    """How many of F1, F2, F3 stopped more than `margin` rad short of full closure.

    `hand` is ArmState.hand: [F1, F2, F3 proximal, spread]. A finger that closes on nothing
    runs to the end of its range; one that stalls earlier is blocked by something.
    """
    closed = params.PROXIMAL_RANGE[1] - margin
    return int(np.count_nonzero(np.asarray(hand[:3]) < closed))


def holds_object(hand: np.ndarray, margin: float, least: int) -> bool:
    """Whether the fingers show an object between them (at least `least` blocked fingers)."""
    return blocked_fingers(hand, margin) >= least


def held_mass(states: Sequence[ArmState]) -> float:
    """The mass (kg) the arm's joint torques say the hand holds, GRASP_DEPTH in front of the
    palm, with the fingers' links standing as best explains them (`model.held_mass`): the
    torques and positions of `states` (the arm at rest) averaged, the fingers as in the last. It
    is the weight the arm feels, so it does not need the cameras to see the hand (the lifted arm
    often hides it from them)."""
    torques = np.mean([st.torques for st in states], axis=0)
    positions = np.mean([st.positions for st in states], axis=0)
    return model.held_mass(positions, states[-1].hand, torques, GRASP_DEPTH)


def grasp_point(grasp: Grasp) -> np.ndarray:
    """Where the object is: GRASP_DEPTH beyond the palm along its +z (the approach)."""
    pose = grasp.palm_pose
    approach = Rotation.from_quat(np.asarray(pose.quaternion)).apply([0.0, 0.0, 1.0])
    point: np.ndarray = np.asarray(pose.position, dtype=float) + GRASP_DEPTH * approach
    return point


def table_points_near(scene: Scene, center: np.ndarray, radius: float, top: float) -> int:
    """Cloud points within `radius` of `center` along the table and 1 cm..`top` above it.

    Raises ValueError when the scene has no table plane.
    """
    if scene.table_plane is None:
        raise ValueError("perception gave no table plane")
    normal, offset = np.asarray(scene.table_plane[:3]), float(scene.table_plane[3])
    pts = np.asarray(scene.points, dtype=float)
    height = pts @ normal + offset
    along = (pts - center) - np.outer((pts - center) @ normal, normal)
    near = np.linalg.norm(along, axis=1) < radius
    return int(np.count_nonzero(near & (height > 0.01) & (height < top)))
