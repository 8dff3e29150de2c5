"""Stages 1-5 of Table 1 below the orchestrator: grasp points from the cloud, palm poses from
points and orientations, arm IK, and the finger configuration with which nothing collides.

Grasp points without images (`cloud_points`): the cloud less the table (the scene's plane, else
the dominant near-horizontal plane that RANSAC finds) and less what the arm cannot reach, thinned
to one point per voxel and sampled uniformly over the voxels, so large surfaces do not drown
small objects.

Palm poses slide in their palm plane onto the centroid of the object around their grasp point
(`object_labels`: connected components of the cloud above the table; `object_centres`,
`centre_on_objects`), and back off along their approach until the closing fingers clear the
table (`clear_of_table`), so that low objects get candidates whose fingertips sweep in just
above it.

A candidate's finger configuration (`FingerSelector`): its sampled preshape, then the configured
options in order, are tried at its spread, and the first is kept with which (a) the open hand
presses no more than the tolerance into the cloud's octree or the table, (b) its approach from
APPROACH_DISTANCE back is clear, and (c) unless hand-only, the arm is free of self-collision, no
arm link (the hand's base included) comes within `arm_clearance` of the cloud above the table or
of the table. Every returned candidate passed all three: none is kept unchecked.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import coal
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from stair_grasp.common import table_plane
from stair_grasp.common.robot import model, params
from stair_grasp.common.voxels import voxel_keys
from stair_grasp.grasp_planner import kinematics
from stair_grasp.grasp_planner.arm_collision import (
    ArmCollisionChecker,
    TableSlab,
    cloud_octree,
    split_table,
)
from stair_grasp.grasp_planner.hand_model import (
    HandCollisionChecker,
    box_half_extents,
    box_poses,
    closing_corners,
    fingertip_reach,
)
from stair_grasp.grasp_planner.settings import FingerParams, IKParams, PointParams

log = logging.getLogger(__name__)

#: A table plane is fitted to at least this many points, holds at least this share of the
#: cloud and is this close to level.
_TABLE_MIN_POINTS = 50
_TABLE_MIN_SHARE = 0.2
_TABLE_MIN_NZ = 0.95
_PALM = 0  # the palm's index among the hand's boxes
_NO_POINTS = np.zeros((0, 3))
#: Why stage 4 rejects a candidate (FingerChoice.rejected).
REJECTIONS = ("hand_collision", "approach_blocked", "arm_collision")
#: Fewest points an object has; fewer are a speck of noise.
_OBJECT_MIN_POINTS = 4
#: Radius of the balls that test the palm's swept volume for cloud points (metres).
_PRUNE_RADIUS = 0.02


def estimate_table_plane(points: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """The table plane (a, b, c, d), normal up, of a cloud that came without one, as perception
    fits it (common.table_plane); None if the dominant plane is not level or too small a share
    of the cloud to be the table."""
    if len(points) < _TABLE_MIN_POINTS:
        return None
    try:
        plane, inliers = table_plane.fit_table_plane(points, seed=int(rng.integers(2**31)))
    except table_plane.NoPlaneError:
        return None
    if inliers.mean() < _TABLE_MIN_SHARE or plane[2] < _TABLE_MIN_NZ:
        return None
    return plane


def above_plane(points: np.ndarray, plane: np.ndarray | None, clearance: float) -> np.ndarray:
    """Mask (N,) of the points more than `clearance` above the plane (all, without one)."""
    if plane is None:
        return np.ones(len(points), bool)
    return np.asarray(points @ plane[:3] + plane[3] > clearance)


def graspable(points: np.ndarray, plane: np.ndarray | None, params: PointParams) -> np.ndarray:
    """Mask (N,) of the points that may be grasp points: above the table, within reach."""
    keep = above_plane(points, plane, params.table_clearance)
    keep &= np.linalg.norm(points, axis=1) <= params.max_reach
    return np.asarray(keep & (points[:, 2] >= params.min_height))


def cloud_points(
    points: np.ndarray, plane: np.ndarray | None, params: PointParams, rng: np.random.Generator
) -> np.ndarray:
    """Up to params.count grasp points (P, 3) sampled from the cloud, one per occupied voxel."""
    candidates = points[graspable(points, plane, params)]
    if len(candidates) == 0:
        return np.zeros((0, 3))
    _, first = np.unique(voxel_keys(candidates, params.voxel), return_index=True)
    pick = rng.choice(first, size=min(params.count, len(first)), replace=False)
    return np.asarray(candidates[np.sort(pick)])


def palm_poses(
    points: np.ndarray,
    rotations: np.ndarray,
    standoff: tuple[float, float],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Palm poses (M, 4, 4) from points (P, 3) and rotations (P, R, 3, 3), and each pose's point
    index (M,). The palm surface sits a random standoff back from the point along -approach."""
    P, R = rotations.shape[:2]
    rot = rotations.reshape(P * R, 3, 3)
    index = np.repeat(np.arange(P), R)
    back = rng.uniform(*standoff, size=len(rot))
    T = np.zeros((len(rot), 4, 4))
    T[:, :3, :3] = rot
    T[:, :3, 3] = points[index] - rot[:, :, 2] * back[:, None]
    T[:, 3, 3] = 1.0
    return T, index


def object_labels(objects: cKDTree, gap: float) -> np.ndarray:
    """Labels (N,) of the objects' points (a KD-tree of N points): points closer than `gap` in a
    chain are one object (the connected components of the graph of such pairs); -1 marks the
    points of a speck of fewer than _OBJECT_MIN_POINTS."""
    if objects.n == 0:
        return np.zeros(0, int)
    pairs = objects.query_pairs(gap, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (objects.n,) * 2)
    _, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    return np.asarray(np.where(sizes[labels] >= _OBJECT_MIN_POINTS, labels, -1))


def object_centres(
    points: np.ndarray, objects: cKDTree, labels: np.ndarray, radius: float
) -> np.ndarray:
    """Per grasp point (P, 3): the centroid (P, 3) of the object around it, NaN where none.

    The object around a grasp point: the points of its object (a KD-tree; labels from
    `object_labels`, the nearest object point's) within `radius` of it, the part a hand there
    can hold.
    """
    centres = np.full((len(points), 3), np.nan)
    if objects.n == 0 or len(points) == 0:
        return centres
    _, nearest = objects.query(points, k=1)
    for p, near in enumerate(objects.query_ball_point(points, radius)):
        own = np.asarray(near, int)
        if labels[nearest[p]] >= 0:
            own = own[labels[own] == labels[nearest[p]]]
        if len(own):
            centres[p] = objects.data[own].mean(axis=0)
    return centres


def centre_on_objects(poses: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Palm poses (M, 4, 4) slid in their palm plane so that each approach axis passes through
    its centre (M, 3); orientations and depths along the approach are kept, and poses whose
    centre is NaN do not move. Closing on an object's centroid squeezes it between the fingers
    instead of brushing its side."""
    moved = poses.copy()
    ok = np.all(np.isfinite(centres), axis=1)
    R, offset = poses[ok, :3, :3], centres[ok] - poses[ok, :3, 3]
    moved[ok, :3, 3] += np.einsum(
        "mij,mj->mi", R[:, :, :2], np.einsum("mji,mj->mi", R[:, :, :2], offset)
    )
    return moved


def clear_of_table(
    poses: np.ndarray,
    spreads: np.ndarray,
    preshapes: np.ndarray,
    targets: np.ndarray,
    plane: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Palm poses (M, 4, 4) moved back along their approach just far enough that the hand (each
    pose's spread and preshape) stays above the table plane while its fingers close, and a mask
    (M,) of those kept.

    A hand placed at a fixed standoff from a low object's top reaches through the table with
    its open fingers; backed off until the lowest point its closing fingers pass
    (`closing_corners`) touches the table top, the fingertips sweep in just above the table and
    meet the object low down, rather than stalling against the table on the way. A pose
    is dropped when backing off cannot lift the hand (its approach does not point down) or would
    leave its grasp point, targets (M, 3), beyond the fingers' reach; dropped poses and those
    whose hand is already clear are unchanged; without a plane nothing moves.
    """
    moved, keep = poses.copy(), np.ones(len(poses), bool)
    if plane is None or len(poses) == 0:
        return moved, keep
    n, d = np.asarray(plane[:3], float), float(plane[3])
    pairs, inverse = np.unique(np.c_[spreads, preshapes], axis=0, return_inverse=True)
    for k, (spread, preshape) in enumerate(pairs):
        rows = np.flatnonzero(inverse.reshape(-1) == k)
        R, t = poses[rows, :3, :3], poses[rows, :3, 3]
        up = np.einsum("mji,j->mi", R, n)  # the table's normal in each palm frame
        lowest = t @ n + d + (up @ closing_corners(spread, preshape).T).min(axis=1)
        need = np.maximum(0.0, -lowest)  # how far below the table top the lowest corner is
        rise = -up[:, 2]  # height gained per metre backed off along -z
        back = np.where(need > 0.0, need / np.maximum(rise, 1e-9), 0.0)
        depth = np.einsum("mi,mi->m", targets[rows] - t, R[:, :, 2]) + back
        keep[rows] = (need == 0.0) | ((rise > 1e-3) & (depth <= fingertip_reach(preshape)))
        moved[rows, :3, 3] -= np.where(keep[rows], back, 0.0)[:, None] * R[:, :, 2]
    return moved, keep


def palm_sweep_blocked(
    poses: np.ndarray, cloud: cKDTree | None, plane: np.ndarray | None, tolerance: float
) -> np.ndarray:
    """Mask (M,) of palm poses (M, 4, 4) whose palm, on its way in, would press into the scene.

    The volume the palm box sweeps over the approach (one box from APPROACH_DISTANCE back to the
    pose, as the hand checker sweeps it), shrunk by the tolerance, holding a cloud point or
    reaching below the table plane. Whatever it flags, the hand checker rejects for every finger
    configuration (the octree voxel of such a point meets the same box), so it prunes candidates
    before IK without changing any outcome. Cheaply: balls of _PRUNE_RADIUS packed inside the
    box are tested for a cloud point; a point in the box outside every ball is left to coal.
    cloud: a KD-tree of the points (None: none), the table's own points best left to `plane`.
    """
    if len(poses) == 0:
        return np.zeros(0, bool)
    half = box_half_extents()[_PALM] + [0.0, 0.0, params.APPROACH_DISTANCE / 2] - tolerance
    centre_z = box_poses(0.0, 0.0)[_PALM][2, 3] - params.APPROACH_DISTANCE / 2
    R, origin = poses[:, :3, :3], poses[:, :3, 3]
    centres = origin + centre_z * R[:, :, 2]
    blocked = np.zeros(len(poses), bool)
    if plane is not None:
        signs = model.BOX_CORNER_SIGNS
        corners = centres[:, None] + np.einsum("mij,cj->mci", R, signs * half)
        blocked |= (corners @ plane[:3] + plane[3] < 0).any(axis=1)
    if cloud is None:
        return blocked
    r = min(_PRUNE_RADIUS, float(half.min()))
    axes = [np.linspace(-h + r, h - r, max(1, int(np.ceil((h - r) / r)) + 1)) for h in half]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # Layers of balls from the palm surface back: a pose one layer blocks needs no more queries.
    for z in np.unique(lattice[:, 2])[::-1]:
        todo, layer = np.flatnonzero(~blocked), lattice[lattice[:, 2] == z]
        balls = centres[todo, None] + np.einsum("mij,kj->mki", R[todo], layer)
        dist, _ = cloud.query(balls.reshape(-1, 3), k=1, distance_upper_bound=r)
        blocked[todo] |= np.isfinite(dist).reshape(len(todo), len(layer)).any(axis=1)
    return blocked


def solve_ik(poses: np.ndarray, params: IKParams) -> tuple[np.ndarray, np.ndarray]:
    """One joint solution per palm pose (M, 7), nearest the reference posture, and found (M,)."""
    if len(poses) == 0:
        return np.zeros((0, 7)), np.zeros(0, bool)
    lo, hi = kinematics.DEFAULT_REDUNDANCY[0], kinematics.DEFAULT_REDUNDANCY[-1]
    q, valid = kinematics.ik_palm(poses, np.linspace(lo, hi, params.redundancy_samples))
    return kinematics.choose_solution(q, valid, np.asarray(params.reference, float))


@dataclass(frozen=True)
class FingerChoice:
    """Per candidate: the chosen spread and preshape, whether one was found, and why not."""

    spread: np.ndarray  # (M,)
    preshape: np.ndarray  # (M,)
    ok: np.ndarray  # (M,) bool
    rejected: dict[str, int]  # per failed candidate: the last check other than the hand's own
    # collision that one of its options failed (hand_collision if every option collided)


class FingerSelector:
    """Chooses each candidate's finger configuration against one scene (built once per scene).

    points: the cloud (N, 3) in `base`; table_plane: (a, b, c, d) or None. The hand checker, with
    the conventions' tolerance, tests the hand against the cloud above the table and against the
    table's half-space (points within the tolerance of the plane are the table's). The arm
    checker (one per finger configuration, built when first needed) tests the arm's links
    against each other, the cloud above the table and the table's slab (`table_slab`, as the
    motion planner does; without a plane, the whole cloud); the hand is the hand checker's.
    `arm_of`, another selector of the same scene, lends its arm checkers instead (its cloud).
    """

    def __init__(
        self,
        points: np.ndarray,
        table_plane: np.ndarray | None,
        params: FingerParams,
        with_arm: bool,
        arm_of: FingerSelector | None = None,
    ) -> None:
        self.params = params
        self._arm_of = arm_of
        halfspaces = np.zeros((0, 4)) if table_plane is None else _solid_below(table_plane)
        # The table's own points are left to its exact half-space: an octree of the objects
        # alone answers a box query many times faster than one holding the whole table top.
        objects = points[above_plane(points, table_plane, params.tolerance)]
        self.hand = HandCollisionChecker(objects, halfspaces, params.tolerance)
        self._points, self._plane = points, table_plane
        self._arm_scene: tuple[coal.OcTree | None, TableSlab | np.ndarray | None] | None = None
        self._with_arm = with_arm
        self._arm: dict[tuple[float, float], ArmCollisionChecker] = {}

    def _arm_checker(self, spread: float, preshape: float) -> ArmCollisionChecker:
        if self._arm_of is not None:
            return self._arm_of._arm_checker(spread, preshape)
        key = (float(spread), float(preshape))
        if key not in self._arm:
            if self._arm_scene is None:  # built when first needed: hand-only plans never do
                self._arm_scene = _arm_scene(self._points, self._plane)
            octree, table = self._arm_scene
            self._arm[key] = ArmCollisionChecker(
                octree,
                table,
                *key,
                hand_points=_NO_POINTS,  # the hand is the hand checker's, with its tolerance
                padding=self.params.arm_clearance,
                hand_on_table=False,
            )
        return self._arm[key]

    def choose(
        self, poses: np.ndarray, spreads: np.ndarray, preshapes: np.ndarray, q: np.ndarray | None
    ) -> FingerChoice:
        """For poses (M, 4, 4), each with its sampled spread and preshape (M,), the first preshape
        that passes: its own, then the configured options in order.

        q (M, 7): the arm's joints for each pose (None: hand only, the arm is not checked).
        """
        M = len(poses)
        spread = np.asarray(spreads, float)
        own = np.asarray(preshapes, float).reshape(M, 1)
        options = np.c_[own, np.tile(self.params.preshapes, (M, 1))]
        options[:, 1:][options[:, 1:] == own] = np.nan  # each option once
        preshape = np.full(M, np.nan)
        why = np.full(M, "hand_collision", dtype=object)
        arm_q = q if self._with_arm else None
        pending = np.arange(M)
        for k in range(options.shape[1]):
            todo = pending[~np.isnan(options[pending, k])]
            shape = options[todo, k]
            free = ~self.hand.collides_many(poses[todo], spread[todo], shape)
            idx, shape = todo[free], shape[free]
            clear = self.hand.approach_clear_many(poses[idx], spread[idx], shape)
            why[idx[~clear]] = "approach_blocked"
            idx, shape = idx[clear], shape[clear]
            if arm_q is not None:
                arm_ok = [
                    self._arm_checker(spread[i], p).is_valid(arm_q[i])
                    for i, p in zip(idx, shape, strict=True)
                ]
                valid = np.array(arm_ok, bool).reshape(-1)
                why[idx[~valid]] = "arm_collision"
                idx, shape = idx[valid], shape[valid]
            preshape[idx] = shape
            pending = pending[np.isnan(preshape[pending])]
        ok = ~np.isnan(preshape)
        rejected = {k: int(np.sum(why[~ok] == k)) for k in REJECTIONS}
        return FingerChoice(spread=spread, preshape=preshape, ok=ok, rejected=rejected)


def _arm_scene(
    points: np.ndarray, plane: np.ndarray | None
) -> tuple[coal.OcTree | None, TableSlab | np.ndarray | None]:
    """The arm checker's octree and table (`split_table`), or, without a plane, the whole
    cloud's octree and no table."""
    if plane is None:
        return cloud_octree(points), None
    above, table = split_table(points, plane)
    return cloud_octree(above), table


def _solid_below(plane: np.ndarray) -> np.ndarray:
    """The half-space row (n, d) with n . x <= d below the table plane (a, b, c, d)."""
    n = np.asarray(plane[:3], float)
    return np.array([[*n, -float(plane[3])]])
