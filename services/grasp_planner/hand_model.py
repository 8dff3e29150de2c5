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
coal's cached collision functors once), best many at a time (`collides_many`,
`approach_clear_many`): boxes that clearly miss or clearly press into the scene are settled in
numpy (half-spaces exactly, the octree on its voxel grid), only those within _MARGIN of either
answer go to coal, so the answers are coal's. `hand_collides` and `approach_clear` are one-shot.
"""

from __future__ import annotations

from functools import lru_cache

import coal
import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull

from stair_grasp.common.robot import model, params
from stair_grasp.common.voxels import cell_keys

#: Voxel size of the octree built from a point cloud (metres).
OCTREE_RESOLUTION = 0.005
#: Largest step between the hand poses tested along the approach (metres): at most twice the
#: tolerance, so the sampled sweep misses only slivers shallower than the tolerance, and less than
#: the thinnest shrunk finger box (16 - 2 * 4 mm) plus a voxel, so no surface slips between steps.
SWEEP_STEP = 0.008
#: Closure samples used to trace the volume the closing fingers sweep.
_CLOSURE_SAMPLES = 24
_PALM_INDEX = 0
#: Boxes this close (metres) to touching an obstacle are left to coal.
_MARGIN = 1e-5
#: Pieces a box is cut into to be tested against the voxel grid; cells in its summed-area table.
_PIECES = 8
_MAX_CELLS = 2_000_000


def _check_hand(spread: float, preshape: float) -> tuple[float, float]:
    s, p = float(spread), float(preshape)
    lo, hi = params.SPREAD_RANGE
    if not (np.isfinite(s) and lo <= s <= hi):
        raise ValueError(f"spread must be in [{lo}, {hi}], got {spread}")
    if not params.PRESHAPE_RANGE[0] <= p <= params.PRESHAPE_RANGE[1]:
        raise ValueError(f"preshape must be in {params.PRESHAPE_RANGE}, got {preshape}")
    return s, p


@lru_cache(maxsize=1)
def _half_extents() -> np.ndarray:
    """Half extents (7, 3) of the hand's boxes, the palm's first."""
    names = [o.name for o in model.hand_collision_model().geometryObjects]
    if not names[_PALM_INDEX].startswith(model.PALM_FRAME):
        raise RuntimeError(f"expected the palm box first, got {names}")
    half = model.hand_boxes(0.0, 0.0)[1]
    half.flags.writeable = False
    return half


def _placements(spread: float, preshape: float, distal: float | None = None) -> np.ndarray:
    """Poses (7, 4, 4) of the hand's boxes in the palm frame; distal angle coupled by default."""
    return model.hand_boxes(spread, preshape, distal)[0]


@lru_cache(maxsize=4096)
def _box_poses(spread: float, preshape: float) -> np.ndarray:
    poses = _placements(spread, preshape)
    poses.flags.writeable = False
    return poses


def box_half_extents() -> np.ndarray:
    """Half extents (7, 3) of the hand's boxes: palm, then F1, F2, F3 proximal/distal links."""
    return _half_extents().copy()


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
    signs = model.BOX_CORNER_SIGNS
    local = signs[None] * half[:, None, :]  # (K, 8, 3)
    pts = np.einsum("kij,kcj->kci", poses[:, :3, :3], local) + poses[:, None, :3, 3]
    return np.asarray(pts.reshape(-1, 3))


@lru_cache(maxsize=4096)
def _hand_corners(spread: float, preshape: float) -> np.ndarray:
    corners = _corners(box_half_extents(), _box_poses(spread, preshape))
    corners.flags.writeable = False
    return corners


def hand_corners(spread: float, preshape: float) -> np.ndarray:
    """Corners (56, 3) of the hand's collision boxes in the palm frame (the palm's 8 first)."""
    return _hand_corners(*_check_hand(spread, preshape))


@lru_cache(maxsize=4096)
def _closing_corners(spread: float, preshape: float) -> np.ndarray:
    upright = max(preshape, np.pi / 2)
    angles = np.linspace(preshape, upright, max(2, int(np.ceil((upright - preshape) / 0.1)) + 1))
    corners = np.concatenate([_hand_corners(spread, float(a)) for a in angles])
    corners.flags.writeable = False
    return corners


def closing_corners(spread: float, preshape: float) -> np.ndarray:
    """Corners (K, 3) in the palm frame of the hand's boxes as the fingers close from preshape
    until they stand upright (every 0.1 rad at most): the fingertips go out along +z on the way,
    then come back, so these bound how far the closing hand reaches along the approach."""
    return _closing_corners(*_check_hand(spread, preshape))


def fingertip_reach(preshape: float) -> float:
    """How far out along the approach (+z of the palm frame, metres) the fingers reach.

    The highest point of the finger boxes, the distal links coupled; it does not depend on spread.
    """
    return float(hand_corners(0.0, preshape)[8:, 2].max())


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
    if T.shape != (4, 4):
        raise ValueError(f"a pose must be a finite 4x4 matrix, got shape {T.shape}")
    return np.asarray(_check_poses(T[None])[0])


def _check_poses(poses: ArrayLike) -> np.ndarray:
    T = np.asarray(poses, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"poses must be finite 4x4 matrices (M, 4, 4), got shape {T.shape}")
    R = T[:, :3, :3]
    if not np.all(np.isclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-6)):
        raise ValueError("pose rotation is not orthonormal")
    return T


def _check_hands(spreads: ArrayLike, preshapes: ArrayLike, count: int) -> np.ndarray:
    """Box poses (M, 7, 4, 4) in the palm frame for M spreads and preshapes, each pair checked."""
    s, p = np.asarray(spreads, dtype=float), np.asarray(preshapes, dtype=float)
    if s.shape != (count,) or p.shape != (count,):
        raise ValueError(f"need {count} spreads and preshapes, got {s.shape} and {p.shape}")
    pairs, inverse = np.unique(np.c_[s, p], axis=0, return_inverse=True)
    boxes = np.array([_box_poses(*_check_hand(*pair)) for pair in pairs]).reshape(-1, 7, 4, 4)
    return boxes[inverse.reshape(-1)]


def make_octree(points: np.ndarray, resolution: float = OCTREE_RESOLUTION) -> coal.OcTree:
    """A coal octree of the points (N, 3), voxels `resolution` wide."""
    pts = _check_points(points)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError("an octree needs at least one point and only finite coordinates")
    return coal.makeOctree(np.ascontiguousarray(pts), float(resolution))


def _octree_cells(points: np.ndarray, res: float) -> np.ndarray:
    """The cells (N, 3) that `make_octree(points, res)` fills, one per point: octomap keys a
    point by floor(x * (1 / res)) in double precision, the arithmetic done here."""
    return np.floor(np.asarray(points, np.float64) * (1.0 / res)).astype(np.int64)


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
        cells = None
        if isinstance(obstacles, np.ndarray | list):
            pts = _check_points(obstacles)
            if len(pts):  # one point per cell fills the same cells, in a fraction of the time
                cells = _octree_cells(pts, OCTREE_RESOLUTION)
                _, first = np.unique(cell_keys(cells), return_index=True)
                pts, cells = pts[first], cells[first]
            obstacles = make_octree(pts) if len(pts) else None
        self._octree = obstacles
        planes = np.zeros((0, 4)) if halfspaces is None else np.asarray(halfspaces, float)
        if planes.ndim != 2 or planes.shape[1] != 4 or not np.all(np.isfinite(planes)):
            raise ValueError(f"halfspaces must be finite rows (nx, ny, nz, d), got {planes.shape}")
        norms = np.linalg.norm(planes[:, :3], axis=1)
        if np.any(norms < 1e-9):
            raise ValueError("a half-space needs a non-zero normal")
        planes = planes / norms[:, None]
        self._planes = planes
        self._halfspaces = [coal.Halfspace(p[:3], p[3]) for p in planes]
        self._request = coal.CollisionRequest()
        half = box_half_extents()
        sweep_half = half[_PALM_INDEX] + [0.0, 0.0, params.APPROACH_DISTANCE / 2]
        # A larger tolerance thins the shrunk finger boxes: step finer so no surface slips by.
        voxel = 0.0 if self._octree is None else self._octree.getResolution()
        thinnest = 2 * float(np.min(half[1:] - tolerance))
        step = max(min(SWEEP_STEP, thinnest + voxel), 1e-3)
        offsets = np.linspace(
            0.0, params.APPROACH_DISTANCE, int(np.ceil(params.APPROACH_DISTANCE / step)) + 1
        )
        self._backs = np.broadcast_to(np.eye(4), (len(offsets), 4, 4)).copy()
        self._backs[:, 2, 3] = -offsets
        # Per obstacle: functors for the 7 boxes, then the palm box swept over the approach.
        scene = ([] if self._octree is None else [self._octree]) + self._halfspaces
        # coal's functors hold raw pointers: the shapes must live as long as the checker.
        self._shapes = [_shrunk(h, tolerance) for h in half] + [_shrunk(sweep_half, tolerance)]
        self._halves = np.array([shape.halfSide for shape in self._shapes])
        self._functors = [
            [coal.ComputeCollision(shape, obstacle) for shape in self._shapes] for obstacle in scene
        ]
        self._voxels: _Voxels | None = None
        if self._octree is not None:
            res = float(self._octree.getResolution())
            self._voxels = (
                _Voxels.of_octree(self._octree, self._halves)
                if cells is None
                else _Voxels(cells, res, True, self._halves)
            )
        self._tf, self._identity = coal.Transform3s(), coal.Transform3s()

    def _hits(self, index: int, T: np.ndarray) -> bool:
        """coal's answer for shape `index` at pose T (4x4) against every obstacle."""
        self._tf.setRotation(T[:3, :3])
        self._tf.setTranslation(T[:3, 3])
        for functors in self._functors:
            result = coal.CollisionResult()
            if functors[index](self._tf, self._identity, self._request, result):
                return True
        return False

    def _any_hit(self, poses: np.ndarray, shapes: np.ndarray) -> np.ndarray:
        """Per row of poses (M, K, 4, 4) of the shapes (K,): whether any of them hits the scene.

        Boxes that clearly press into or clearly miss every obstacle are settled in numpy;
        coal decides the rest, one row at a time until one hits.
        """
        M, K = poses.shape[:2]
        flat, kinds = poses.reshape(-1, 4, 4), np.tile(shapes, M)
        hit, unsure = np.zeros(M * K, bool), np.zeros(M * K, bool)
        for n, d in zip(self._planes[:, :3], self._planes[:, 3], strict=True):
            lowest = flat[:, :3, 3] @ n - np.sum(
                np.abs(n @ flat[:, :3, :3]) * self._halves[kinds], 1
            )
            hit |= lowest < d - _MARGIN
            unsure |= np.abs(lowest - d) <= _MARGIN
        if self._voxels is not None:
            v_hit, v_unsure = self._voxels.classify(flat, kinds)
            hit |= v_hit
            unsure |= v_unsure
        hit, unsure = hit.reshape(M, K), unsure.reshape(M, K)
        found = np.asarray(hit.any(axis=1))
        for m in np.flatnonzero(~found & unsure.any(axis=1)):
            found[m] = any(self._hits(shapes[k], poses[m, k]) for k in np.flatnonzero(unsure[m]))
        return found

    def collides_many(
        self, palm_poses: ArrayLike, spreads: ArrayLike, preshapes: ArrayLike
    ) -> np.ndarray:
        """Mask (M,): which hands, at palm poses (M, 4, 4) in `base` with spreads and preshapes
        (M,), press into the scene."""
        T = _check_poses(palm_poses)
        boxes = _check_hands(spreads, preshapes, len(T))
        return self._any_hit(T[:, None] @ boxes, np.arange(boxes.shape[1]))

    def approach_clear_many(
        self, palm_poses: ArrayLike, spreads: ArrayLike, preshapes: ArrayLike
    ) -> np.ndarray:
        """Mask (M,): which open hands can come in along +z from APPROACH_DISTANCE back.

        The palm box is swept exactly (one longer box); the finger boxes are tested at steps of
        at most SWEEP_STEP (finer for a large tolerance) along the approach, the final pose
        included.
        """
        T = _check_poses(palm_poses)
        boxes = _check_hands(spreads, preshapes, len(T))
        back = np.eye(4)
        back[2, 3] = -params.APPROACH_DISTANCE / 2
        palm = (T @ back) @ boxes[:, _PALM_INDEX]
        fingers = (T[:, None] @ self._backs)[:, :, None] @ boxes[:, None, 1:]
        poses = np.concatenate(
            [palm[:, None], fingers.reshape(len(T), fingers.shape[1] * fingers.shape[2], 4, 4)],
            axis=1,
        )
        shapes = np.r_[
            len(self._shapes) - 1, np.tile(np.arange(1, boxes.shape[1]), len(self._backs))
        ]
        return ~self._any_hit(poses, shapes)

    def collides(self, palm_pose: np.ndarray, spread: float, preshape: float) -> bool:
        """Whether the hand at this palm pose (4x4 in `base`) presses into the scene."""
        return bool(self.collides_many(_check_pose(palm_pose)[None], [spread], [preshape])[0])

    def approach_clear(self, palm_pose: np.ndarray, spread: float, preshape: float) -> bool:
        """Whether the open hand can come in along +z from APPROACH_DISTANCE back to the pose
        (`approach_clear_many` for one pose)."""
        T = _check_pose(palm_pose)[None]
        return bool(self.approach_clear_many(T, [spread], [preshape])[0])


class _Voxels:
    """An octree's occupied voxels on its grid, to settle in numpy the box queries that are far
    from ambiguous (the rest go to coal).

    Each box is cut into about _PIECES pieces: it clearly misses when no occupied voxel
    comes within _MARGIN of any piece's bounding box (a summed-area table of the grid, coarsened
    if the grid is large, counts them), and clearly hits when a piece's centre, well inside the
    box, lies in an occupied voxel.
    """

    def __init__(self, occupied: np.ndarray, res: float, leaves: bool, halves: np.ndarray) -> None:
        """occupied: (K, 3) integer cells (repeats allowed) of a grid `res` wide; leaves: whether
        those are all of the octree's occupied nodes (False: a pruned node, and every box is left
        to coal); halves: (S, 3) half extents of the boxes that will be asked about."""
        self._leaves = leaves
        self._res, self._empty = res, len(occupied) == 0 or not self._leaves
        self._halves, self._pieces = halves, [self._layout(h) for h in halves]
        if self._empty:
            return
        self._origin = occupied.min(axis=0)
        self._span = occupied.max(axis=0) - self._origin + 1
        self._keys = np.unique(self._key(occupied - self._origin))
        self._coarse = 1
        while np.prod(-(-self._span // self._coarse) + 1) > _MAX_CELLS:
            self._coarse *= 2
        shape = -(-self._span // self._coarse)
        # the grid of occupied cells behind a layer of zeros on each axis, summed in place
        self._table = np.zeros(shape + 1, np.int32)
        self._table[tuple(((occupied - self._origin) // self._coarse + 1).T)] = 1
        for axis in range(3):
            np.cumsum(self._table, axis=axis, out=self._table)

    @classmethod
    def of_octree(cls, octree: coal.OcTree, halves: np.ndarray) -> _Voxels:
        """The occupied leaves of any octree (its boxes, a few milliseconds per 5k voxels)."""
        res = float(octree.getResolution())
        boxes = np.array(list(octree.toBoxes()), float).reshape(-1, 6)
        boxes = boxes[boxes[:, 4] >= octree.getOccupancyThres()]
        # A pruned node (coal's makeOctree builds none) leaves every box to coal.
        leaves = bool(np.all(np.isclose(boxes[:, 3], res)))
        return cls(np.floor(boxes[:, :3] / res).astype(np.int64), res, leaves, halves)

    def _layout(self, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A box's pieces: their centres (P, 3) in the box frame and their half extents (3,)."""
        size = max(2 * self._res, float(np.prod(2 * half) / _PIECES) ** (1 / 3))
        n = np.maximum(np.ceil(2 * half / size), 1).astype(int)
        piece = half / n
        return (2 * np.indices(n).reshape(3, -1).T + 1) * piece - half, piece

    def _key(self, cells: np.ndarray) -> np.ndarray:
        """Flat indices (...,) of cells (..., 3) on the grid, relative to its origin."""
        return np.asarray(np.ravel_multi_index(tuple(np.moveaxis(cells, -1, 0)), tuple(self._span)))

    def _occupied(self, points: np.ndarray) -> np.ndarray:
        """Mask (...,) of points (..., 3) that lie in an occupied voxel."""
        cells = np.floor(points / self._res).astype(np.int64) - self._origin
        inside = np.all((cells >= 0) & (cells < self._span), axis=-1)
        keys = self._key(np.where(inside[..., None], cells, 0))
        found = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        return np.asarray(inside & (self._keys[found] == keys))

    def _count(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Occupied (coarse) cells met by the boxes [lo, hi] (..., 3), give or take _MARGIN."""
        shape = np.array(self._table.shape) - 1
        first = np.floor((lo - _MARGIN) / self._res).astype(np.int64) - self._origin
        last = np.floor((hi + _MARGIN) / self._res).astype(np.int64) - self._origin
        i0 = np.minimum(np.maximum(first // self._coarse, 0), shape)
        i1 = np.maximum(np.minimum(last // self._coarse + 1, shape), i0)
        strides = np.array([self._table.shape[1] * self._table.shape[2], self._table.shape[2], 1])
        ends = [(i0[..., d] * strides[d], i1[..., d] * strides[d]) for d in range(3)]
        t = self._table.ravel()
        x0, x1 = ends[0]
        total = 0
        for sign_y, y in ((-1, ends[1][0]), (1, ends[1][1])):
            for sign_z, z in ((-1, ends[2][0]), (1, ends[2][1])):
                total = total + sign_y * sign_z * (t[x1 + y + z] - t[x0 + y + z])
        return np.asarray(total)

    def classify(self, poses: np.ndarray, kinds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per box pose (N, 4, 4) of the boxes `kinds` (N,) (indices into the half extents):
        (clearly hits a voxel, neither clear)."""
        hit, unsure = np.zeros(len(poses), bool), np.full(len(poses), not self._leaves)
        if self._empty or len(poses) == 0:
            return hit, unsure
        R, c = poses[:, :3, :3], poses[:, :3, 3]
        extent = np.einsum("nij,nj->ni", np.abs(R), self._halves[kinds])
        near = np.flatnonzero(self._count(c - extent, c + extent) > 0)  # the rest miss
        for k in np.unique(kinds[near]):
            rows = near[kinds[near] == k]
            local, piece = self._pieces[k]
            centres = c[rows, None] + np.einsum("nij,pj->npi", R[rows], local)
            reach = (np.abs(R[rows]) @ piece)[:, None]  # (N, 1, 3) half extents of piece AABBs
            touched = self._count(centres - reach, centres + reach) > 0  # (N, P)
            if piece.min() > 10 * _MARGIN:
                hit[rows] = np.any(self._occupied(centres) & touched, axis=1)
            unsure[rows] = ~hit[rows] & touched.any(axis=1)
        return hit, unsure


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
