"""How the executive judges a grasp and a lift: finger positions, the cloud between the lifted
fingers, and the cloud on the table."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.common.robot import model, params
from stair_grasp.schemas import Grasp, Scene

#: How far past the palm surface, along the approach, the object is taken to be.
GRASP_DEPTH = 0.05


def blocked_fingers(hand: np.ndarray, margin: float) -> int:
    """How many of F1, F2, F3 stopped more than `margin` rad short of full closure.

    `hand` is ArmState.hand: [F1, F2, F3 proximal, spread]. A finger that closes on nothing
    runs to the end of its range; one that stalls earlier is blocked by something.
    """
    closed = params.PROXIMAL_RANGE[1] - margin
    return int(np.count_nonzero(np.asarray(hand[:3]) < closed))


def holds_object(hand: np.ndarray, margin: float, least: int = 2) -> bool:
    """Whether the fingers show an object between them (at least `least` blocked fingers)."""
    return blocked_fingers(hand, margin) >= least


#: Distal angles tried per finger, from coupled to fully closed: the pucks report the proximal
#: angle only, and a distal link goes on closing after its proximal link has stopped.
DISTAL_SAMPLES = 4


def points_in_hand(
    scene: Scene, positions: np.ndarray, hand: np.ndarray, margin: float, clearance: float
) -> int:
    """Cloud points between the fingers that are not the hand's own: what the hand holds.

    The hand is placed at the arm's joint angles `positions` (7,) with the fingers at their
    measured proximal angles (`hand`, as ArmState.hand), each distal link anywhere from coupled
    to fully closed. Between the fingers: inside the finger links' bounding box in the palm frame
    and in front of the palm. Points within `margin` of a link are the hand's, and points less
    than `clearance` above the table are the table's.
    """
    palm = model.fk_palm(model.arm_model(), positions)
    pts = np.asarray(scene.points, dtype=float)
    local = (pts - palm.translation) @ palm.rotation
    poses, half = _hand_links(np.asarray(hand, dtype=float))
    finger = np.ones(len(poses), dtype=bool)
    finger[:: len(poses) // DISTAL_SAMPLES] = False  # each configuration's palm box comes first
    corners = np.einsum(
        "nij,nkj->nki", poses[finger, :3, :3], model.BOX_CORNER_SIGNS * half[finger, None]
    )
    corners = (corners + poses[finger, None, :3, 3]).reshape(-1, 3)
    lower, upper = corners.min(axis=0), corners.max(axis=0)
    lower[2] = 0.0  # the palm's surface
    inside = np.all((local > lower) & (local < upper), axis=1)
    if scene.table_plane is not None:
        normal, offset = np.asarray(scene.table_plane[:3]), float(scene.table_plane[3])
        inside &= pts @ normal + offset > clearance
    local = local[inside]
    own = np.zeros(len(local), dtype=bool)
    for pose, h in zip(poses, half, strict=True):
        in_box = (local - pose[:3, 3]) @ pose[:3, :3]
        own |= np.linalg.norm(np.maximum(np.abs(in_box) - h, 0.0), axis=1) < margin
    return int(np.count_nonzero(~own))


def _hand_links(hand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand's boxes (poses (n, 4, 4), half extents (n, 3)) in the palm frame at ArmState.hand
    [F1, F2, F3 proximal, spread], for DISTAL_SAMPLES distal angles, one hand_boxes_at each."""
    proximal = hand[:3]
    coupled = np.minimum(params.DISTAL_COUPLING * proximal, params.DISTAL_RANGE[1])
    q = np.empty(8)
    q[[0, 3]] = hand[3]
    q[[1, 4, 6]] = proximal
    poses, half = [], []
    for share in np.linspace(0.0, 1.0, DISTAL_SAMPLES):
        q[[2, 5, 7]] = coupled + share * (params.DISTAL_RANGE[1] - coupled)
        p, h = model.hand_boxes_at(q)
        poses.append(p)
        half.append(h)
    return np.concatenate(poses), np.concatenate(half)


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
