"""The BarrettHand's collision boxes and grasp geometry in the palm frame, checked with coal.

The boxes (palm, three proximal and three distal links; conventions.md) come from the one robot
description: Pinocchio places the hand model's collision geometry for a spread and a preshape.

Collision rule (conventions.md: "presses more than ~4 mm into"): a hand collides when some of the
scene lies more than `tolerance` inside one of its boxes, i.e. the box shrunk by the tolerance on
every side meets the scene (coal refuses a negative security margin against an octree). An
occupied voxel reaches up to its size past the points it holds, so against a cloud the test errs
toward collision by up to one voxel.
A cloud holds surfaces only: a box that passes wholly through a thin surface at the final pose
can overlap it by less than the tolerance, but the approach sweep (`approach_clear`) catches it
on the way in. Give the table as a half-space where it is known: that test is exact.

Use `HandCollisionChecker` to test many hand poses against one scene (it builds the octree and
coal's cached collision functors once); `hand_collides` and `approach_clear` are one-shot forms.
"""

from __future__ import annotations

from functools import lru_cache

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull

from stair_grasp.common.robot import model, params

#: Voxel size of the octree built from a point cloud (metres).
OCTREE_RESOLUTION = 0.005
#: Largest step between the hand poses tested along the approach (metres): at most twice the
#: tolerance, so the sampled sweep misses only slivers shallower than the tolerance, and less than
#: the thinnest shrunk finger box (16 - 2 * 4 mm) plus a voxel, so no surface slips between steps.
SWEEP_STEP = 0.008
#: Closure samples used to trace the volume the closing fingers sweep.
_CLOSURE_SAMPLES = 24
_PALM_INDEX = 0


def _check_hand(spread: float, preshape: float) -> tuple[float, float]:
    s, p = float(spread), float(preshape)
    lo, hi = params.SPREAD_RANGE
    if not (np.isfinite(s) and np.isfinite(p) and lo <= s <= hi):
        raise ValueError(f"spread must be in [{lo}, {hi}], got {spread}")
    if not params.PRESHAPE_RANGE[0] <= p <= params.PRESHAPE_RANGE[1]:
        raise ValueError(f"preshape must be in {params.PRESHAPE_RANGE}, got {preshape}")
    return s, p


@lru_cache(maxsize=1)
def _hand_geometry() -> tuple[pin.Model, pin.GeometryModel, np.ndarray]:
    """The hand model, its collision boxes (palm first) and their half extents (7, 3)."""
    hand, geom = model.hand_model(), model.hand_collision_model()
    names = [o.name for o in geom.geometryObjects]
    if not names[_PALM_INDEX].startswith(model.PALM_FRAME):
        raise RuntimeError(f"expected the palm box first, got {names}")
    half = np.array([o.geometry.halfSide for o in geom.geometryObjects])
    return hand, geom, half


def _placements(spread: float, preshape: float, distal: float | None = None) -> np.ndarray:
    """Poses (7, 4, 4) of the hand's boxes in the palm frame; distal angle coupled by default."""
    hand, geom, _ = _hand_geometry()
    q = model.hand_configuration(spread, preshape)
    if distal is not None:
        q[[2, 5, 7]] = distal
    data, geom_data = hand.createData(), pin.GeometryData(geom)
    pin.updateGeometryPlacements(hand, data, geom, geom_data, q)
    return np.array([m.homogeneous for m in geom_data.oMg])


@lru_cache(maxsize=4096)
def _box_poses(spread: float, preshape: float) -> np.ndarray:
    poses = _placements(spread, preshape)
    poses.flags.writeable = False
    return poses


def box_half_extents() -> np.ndarray:
    """Half extents (7, 3) of the hand's boxes: palm, then F1, F2, F3 proximal/distal links."""
    return _hand_geometry()[2].copy()


def box_poses(spread: float, preshape: float) -> np.ndarray:
    """Poses (7, 4, 4) in the palm frame of the boxes of `box_half_extents`, fingers at preshape."""
    return _box_poses(*_check_hand(spread, preshape)).copy()


def hand_boxes(spread: float, preshape: float) -> list[tuple[coal.Box, np.ndarray]]:
    """The hand's collision boxes as coal shapes with their 4x4 poses in the palm frame."""
    half = box_half_extents()
    return [
        (coal.Box(*(2 * h)), pose)
        for h, pose in zip(half, box_poses(spread, preshape), strict=True)
    ]


def _corners(half: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """All box corners (K * 8, 3) in the palm frame."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    local = signs[None] * half[:, None, :]  # (K, 8, 3)
    pts = np.einsum("kij,kcj->kci", poses[:, :3, :3], local) + poses[:, None, :3, 3]
    return np.asarray(pts.reshape(-1, 3))


def fingertip_reach(preshape: float) -> float:
    """How far out along the approach (+z of the palm frame, metres) the fingers reach.

    The highest point of the finger boxes, the distal links coupled; it does not depend on spread.
    """
    _, p = _check_hand(0.0, preshape)
    return float(_corners(box_half_extents()[1:], _box_poses(0.0, p)[1:])[:, 2].max())


@lru_cache(maxsize=1024)
def _grasp_region(spread: float, preshape: float) -> tuple[np.ndarray, float]:
    """Half-plane equations (K, 3) of the region's footprint and its height."""
    half = box_half_extents()[1:]
    start = min(preshape, np.pi / 2)
    corners = []
    for angle in np.linspace(start, params.PROXIMAL_RANGE[1], _CLOSURE_SAMPLES):
        corners.append(_corners(half, _placements(spread, angle)[1:]))
    # Once the proximal links stop, the TorqueSwitch drives the distal links on to their limit.
    corners.append(
        _corners(half, _placements(spread, params.PROXIMAL_RANGE[1], params.DISTAL_RANGE[1])[1:])
    )
    pts = np.concatenate(corners)
    return ConvexHull(pts[:, :2]).equations, float(pts[:, 2].max())


def points_in_grasp_region(
    points_palm: np.ndarray, spread: float, preshape: float = np.pi / 2
) -> np.ndarray:
    """Mask (N,) of points (N, 3), in the palm frame, inside the volume the closing fingers sweep.

    The region is the prism above the palm surface (0 < z <= the highest point the fingers pass)
    whose footprint is the convex hull, in the palm plane, of the finger boxes as the fingers
    close from the preshape (at most pi/2, upright) to fully curled, the distal links then driven
    to their limit: the space between the fingers that a closing hand encloses.
    """
    pts = _check_points(points_palm)
    s, p = _check_hand(spread, preshape)
    equations, height = _grasp_region(s, p)
    inside = np.all(pts[:, :2] @ equations[:, :2].T + equations[:, 2] <= 1e-12, axis=1)
    return np.asarray(inside & (pts[:, 2] > 0.0) & (pts[:, 2] <= height))


def points_in_palm_frame(points: np.ndarray, palm_pose: np.ndarray) -> np.ndarray:
    """Points (N, 3) given in `base` expressed in the palm frame whose pose in `base` is given."""
    pts = _check_points(points)
    T = _check_pose(palm_pose)
    return np.asarray((pts - T[:3, 3]) @ T[:3, :3])


def _check_points(points: ArrayLike) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    return pts


def _check_pose(pose: np.ndarray) -> np.ndarray:
    T = np.asarray(pose, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"a pose must be a finite 4x4 matrix, got shape {T.shape}")
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise ValueError("pose rotation is not orthonormal")
    return T


def make_octree(points: np.ndarray, resolution: float = OCTREE_RESOLUTION) -> coal.OcTree:
    """A coal octree of the points (N, 3), voxels `resolution` wide."""
    pts = _check_points(points)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError("an octree needs at least one point and only finite coordinates")
    return coal.makeOctree(np.ascontiguousarray(pts), float(resolution))


def _transform(T: np.ndarray) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _shrunk(half: np.ndarray, by: float) -> coal.Box:
    return coal.Box(*np.maximum(2 * (half - by), 1e-6))


class HandCollisionChecker:
    """Tests hand poses against one scene: an octree (or points) and optional half-spaces.

    obstacles: a coal.OcTree, or points (N, 3) in `base` (N may be 0), or None.
    halfspaces: (K, 4) rows (nx, ny, nz, d), each the solid region n . x <= d, e.g. the table.
    """

    def __init__(
        self,
        obstacles: coal.OcTree | np.ndarray | None,
        halfspaces: np.ndarray | None = None,
        tolerance: float = params.COLLISION_TOLERANCE,
    ) -> None:
        if not tolerance >= 0.0:
            raise ValueError(f"tolerance must be >= 0, got {tolerance}")
        if isinstance(obstacles, np.ndarray | list):
            pts = _check_points(obstacles)
            obstacles = make_octree(pts) if len(pts) else None
        self._octree = obstacles
        planes = np.zeros((0, 4)) if halfspaces is None else np.asarray(halfspaces, float)
        if planes.ndim != 2 or planes.shape[1] != 4 or not np.all(np.isfinite(planes)):
            raise ValueError(f"halfspaces must be finite rows (nx, ny, nz, d), got {planes.shape}")
        norms = np.linalg.norm(planes[:, :3], axis=1)
        if np.any(norms < 1e-9):
            raise ValueError("a half-space needs a non-zero normal")
        planes = planes / norms[:, None]
        self._halfspaces = [coal.Halfspace(p[:3], p[3]) for p in planes]
        self._request = coal.CollisionRequest()
        half = box_half_extents()
        sweep_half = half[_PALM_INDEX] + [0.0, 0.0, params.APPROACH_DISTANCE / 2]
        # A larger tolerance thins the shrunk finger boxes: step finer so no surface slips by.
        voxel = 0.0 if self._octree is None else self._octree.getResolution()
        thinnest = 2 * float(np.min(half[1:] - tolerance))
        self._step = max(min(SWEEP_STEP, thinnest + voxel), 1e-3)
        # Per obstacle: functors for the 7 boxes, then the palm box swept over the approach.
        scene = ([] if self._octree is None else [self._octree]) + self._halfspaces
        # coal's functors hold raw pointers: the shapes must live as long as the checker.
        self._shapes = [_shrunk(h, tolerance) for h in half] + [_shrunk(sweep_half, tolerance)]
        self._functors = [
            [coal.ComputeCollision(shape, obstacle) for shape in self._shapes] for obstacle in scene
        ]

    def _hits(self, index: int, T: np.ndarray) -> bool:
        tf, identity = _transform(T), coal.Transform3s()
        for functors in self._functors:
            result = coal.CollisionResult()
            if functors[index](tf, identity, self._request, result):
                return True
        return False

    def collides(self, palm_pose: np.ndarray, spread: float, preshape: float) -> bool:
        """Whether the hand at this palm pose (4x4 in `base`) presses into the scene."""
        T = _check_pose(palm_pose)
        poses = T @ _box_poses(*_check_hand(spread, preshape))
        return any(self._hits(k, poses[k]) for k in range(len(poses)))

    def approach_clear(self, palm_pose: np.ndarray, spread: float, preshape: float) -> bool:
        """Whether the open hand can come in along +z from APPROACH_DISTANCE back to the pose.

        The palm box is swept exactly (one longer box); the finger boxes are tested at steps of
        at most SWEEP_STEP (finer for a large tolerance) along the approach, the final pose
        included.
        """
        T = _check_pose(palm_pose)
        boxes = _box_poses(*_check_hand(spread, preshape))
        back = np.eye(4)
        back[2, 3] = -params.APPROACH_DISTANCE / 2
        if self._hits(len(boxes), T @ back @ boxes[_PALM_INDEX]):
            return False
        steps = int(np.ceil(params.APPROACH_DISTANCE / self._step)) + 1
        for offset in np.linspace(0.0, params.APPROACH_DISTANCE, steps):
            back[2, 3] = -offset
            poses = T @ back @ boxes
            if any(self._hits(k, poses[k]) for k in range(1, len(poses))):
                return False
        return True


def hand_collides(
    obstacles: coal.OcTree | np.ndarray,
    palm_pose: np.ndarray,
    spread: float,
    preshape: float,
    tolerance: float = params.COLLISION_TOLERANCE,
) -> bool:
    """One-shot `HandCollisionChecker(obstacles, tolerance=tolerance).collides(...)`."""
    return HandCollisionChecker(obstacles, tolerance=tolerance).collides(
        palm_pose, spread, preshape
    )


def approach_clear(
    obstacles: coal.OcTree | np.ndarray,
    palm_pose: np.ndarray,
    spread: float,
    preshape: float,
    tolerance: float = params.COLLISION_TOLERANCE,
) -> bool:
    """One-shot `HandCollisionChecker(obstacles, tolerance=tolerance).approach_clear(...)`."""
    checker = HandCollisionChecker(obstacles, tolerance=tolerance)
    return checker.approach_clear(palm_pose, spread, preshape)
