"""State validity of the WAM with the BarrettHand: arm and hand links against a scene and itself.

The robot's collision geometry is the shared URDF's (`common.robot.model.arm_collision_model`,
the hand locked at the grasp's spread and preshape, its self-collision pairs between links at
least two joints apart). The scene is added to it as Pinocchio geometry objects, so one call of
`pin.computeCollisions` does forward kinematics and every coal test in C++:

- the cloud as a coal octree (voxels `OCTREE_RESOLUTION` wide), tested against every moving link;
  the hand's boxes (palm and fingers) may be given a cloud of their own, e.g. the cloud without the
  object being grasped (see `points_outside`);
- the table as a coal box (`TableSlab`, from `table_slab`): its top on the table plane, its
  extent in the plane that of the cloud's points on the plane plus `TABLE_EDGE_MARGIN`, reaching
  `TABLE_DEPTH` below the top, tested against links from the shoulder (J2) outward (the base and
  the J1 housing sit at or below the table top by design). A table has edges: the folded arm
  behind the shoulder (`params.WAM_HOME`) reaches below the table's top, but not over the table.
  A plane alone (extent unknown) is a coal half-space: no link goes below it anywhere. The
  cloud's own table points (`points_above_table`) are better left to the table's shape: it is
  exact and far cheaper than their voxels.

Scene pairs are padded by `padding` (coal's security margin): motions are checked only at a
resolution (`motion_resolution`), so the padding must cover how far a link moves between two
checked states. Self-collision pairs get `self_padding`; the hand's boxes against the table may
get a padding of their own (`hand_table_padding`): grasps of objects on a table bring the
fingertips within millimetres of it, where the hand model's rule (`hand_model`) is the judge.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import hand_model

#: Voxel size of the cloud's octree for the arm (metres): coarser than the hand's, the links are
#: padded by more than a voxel anyway.
OCTREE_RESOLUTION = 0.01
#: Default clearance kept between the robot and the scene (metres).
DEFAULT_PADDING = 0.015
#: Cloud points this close above the table plane are the table's (metres).
TABLE_BAND = 0.01
#: Cloud points this close to the table plane (either side) give the table's extent (metres).
TABLE_EXTENT_BAND = 0.015
#: How far the table's box reaches beyond the table points seen, in the plane (metres).
TABLE_EDGE_MARGIN = 0.05
#: How far below its top the table's box reaches (metres): no link goes under the table.
TABLE_DEPTH = 0.5
#: Default clearance between the robot's own links (metres).
DEFAULT_SELF_PADDING = 0.0
#: About the farthest a collision shape reaches from the shoulder (upper arm, forearm, wrist,
#: flange to palm, fingers), metres: a joint step dq moves no link point much more than
#: REACH * |dq| (an estimate: the levers of the wrist joints are far shorter).
REACH = 1.2
_HAND_PREFIXES = ("bh_palm", "bh_f")
_CLOUD, _HAND_CLOUD, _TABLE = "scene_cloud", "scene_hand_cloud", "scene_table"
#: Links below this joint index are not tested against the table (base and J1 housing).
_FIRST_TABLE_JOINT = 2


@dataclass(frozen=True)
class Contact:
    """A colliding pair, by geometry name (robot link shapes or scene_cloud/scene_table)."""

    first: str
    second: str

    def __str__(self) -> str:
        return f"{self.first} vs {self.second}"


def points_outside(
    points: np.ndarray, palm_pose: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """The points (N, 3) in `base` outside the box lower <= p <= upper (3,) of the palm frame."""
    local = hand_model.points_in_palm_frame(points, palm_pose)
    inside = np.all((local >= lower) & (local <= upper), axis=1)
    return np.asarray(np.asarray(points)[~inside])


def points_above_table(points: np.ndarray, table_plane: np.ndarray, band: float) -> np.ndarray:
    """The points (N, 3) more than `band` above the table plane (a, b, c, d): the table's own
    points (and what lies below it) are the half-space's job, exactly and far cheaper."""
    plane = np.asarray(table_plane, dtype=float)
    norm = float(np.linalg.norm(plane[:3]))
    pts = np.asarray(points)
    return np.asarray(pts[(pts @ plane[:3] + plane[3]) / norm > band])


def split_table(
    points: np.ndarray, table_plane: np.ndarray
) -> tuple[np.ndarray, TableSlab | np.ndarray]:
    """The scene as the checker takes it, from points (N, 3) in `base` and the table plane
    (a, b, c, d): the points more than TABLE_BAND above the table, and the table as its
    `table_slab`, or as the plane (the solid below it) when no point lies on it."""
    slab = table_slab(table_plane, points)
    table = np.asarray(table_plane, dtype=float) if slab is None else slab
    return points_above_table(points, table_plane, TABLE_BAND), table


def _octree(points: np.ndarray | coal.OcTree | None) -> coal.OcTree | None:
    if points is None or isinstance(points, coal.OcTree):
        return points
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    return hand_model.make_octree(pts, OCTREE_RESOLUTION) if len(pts) else None


def cloud_octree(points: np.ndarray) -> coal.OcTree | None:
    """The octree the checker builds from points (N, 3) (None for no points), to share it."""
    return _octree(points)


def table_halfspace(table_plane: np.ndarray) -> coal.Halfspace:
    """The solid below a table plane (a, b, c, d), normal up, n . p + d = 0 on the top."""
    plane = np.asarray(table_plane, dtype=float)
    if plane.shape != (4,) or not np.all(np.isfinite(plane)):
        raise ValueError(f"table_plane must be 4 finite numbers, got {plane.shape}")
    norm = float(np.linalg.norm(plane[:3]))
    if norm < 1e-9:
        raise ValueError("table_plane needs a non-zero normal")
    return coal.Halfspace(plane[:3] / norm, -plane[3] / norm)


@dataclass(frozen=True)
class TableSlab:
    """The table as a box: `half_extents` (3,) in its own frame, whose pose in `base` is `pose`
    (4, 4): z along the plane's normal, the top face on the plane."""

    half_extents: np.ndarray
    pose: np.ndarray

    @property
    def top_corners(self) -> np.ndarray:
        """The top face's corners (4, 3) in `base`."""
        hx, hy, hz = self.half_extents
        local = np.array([[x, y, hz] for x in (-hx, hx) for y in (-hy, hy)])
        return np.asarray(local @ self.pose[:3, :3].T + self.pose[:3, 3])


def table_slab(
    table_plane: np.ndarray,
    points: np.ndarray,
    *,
    band: float = TABLE_EXTENT_BAND,
    margin: float = TABLE_EDGE_MARGIN,
    depth: float = TABLE_DEPTH,
) -> TableSlab | None:
    """The table under a plane (a, b, c, d) as far as the cloud (N, 3) in `base` shows it: the
    points within `band` of the plane, their extent along the plane's axes (base x and y laid
    into the plane) grown by `margin`, `depth` deep. None if no point lies on the plane."""
    table_halfspace(table_plane)  # validates the plane
    plane = np.asarray(table_plane, dtype=float)
    norm = float(np.linalg.norm(plane[:3]))
    n, d = plane[:3] / norm, plane[3] / norm
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    on = pts[np.abs(pts @ n + d) <= band]
    if not len(on):
        return None
    # In-plane axes: base x projected into the plane (base y when the plane is upright in x).
    first = np.eye(3)[0] if abs(n[0]) < 0.9 else np.eye(3)[1]
    u = first - n * (first @ n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    R = np.column_stack([u, v, n])
    local = on @ R[:, :2]
    lo, hi = local.min(axis=0) - margin, local.max(axis=0) + margin
    centre2 = (lo + hi) / 2
    pose = np.eye(4)
    pose[:3, :3] = R
    pose[:3, 3] = R[:, :2] @ centre2 - n * d - n * depth / 2
    half = np.array([*(hi - lo) / 2, depth / 2])
    return TableSlab(half_extents=half, pose=pose)


class ArmCollisionChecker:
    """Tests arm configurations q (7,) of the arm holding its hand at (spread, preshape).

    points: the cloud (N, 3) in `base` (or its `cloud_octree`), or None. hand_points: the cloud
    the hand's boxes are tested against (None: the same; no points: none). table: its
    `TableSlab`, or a plane (a, b, c, d) for the solid below it, or None; hand_on_table=False
    leaves the hand and the table to another judge (e.g. the hand model's tolerance).
    Thread-safe (one check at a time); `checks` counts the configurations tested.
    """

    def __init__(
        self,
        points: np.ndarray | coal.OcTree | None,
        table: TableSlab | np.ndarray | None,
        spread: float,
        preshape: float,
        *,
        hand_points: np.ndarray | coal.OcTree | None = None,
        padding: float = DEFAULT_PADDING,
        self_padding: float = DEFAULT_SELF_PADDING,
        hand_table_padding: float | None = None,
        hand_on_table: bool = True,
    ) -> None:
        hand_table = padding if hand_table_padding is None else hand_table_padding
        if not (padding >= 0.0 and self_padding >= 0.0 and hand_table >= 0.0):
            raise ValueError(f"paddings must be >= 0, got {padding}, {self_padding}, {hand_table}")
        self.spread, self.preshape, self.padding = float(spread), float(preshape), float(padding)
        self._model = model.arm_model(self.spread, self.preshape)
        geom = model.arm_collision_model(self.spread, self.preshape)
        # (name, parent joint) per robot shape, copied: adding objects reallocates the vector.
        robot = [(o.name, int(o.parentJoint)) for o in geom.geometryObjects]
        self._n_robot = len(robot)
        cloud = _octree(points)
        hand_cloud = cloud if hand_points is None else _octree(hand_points)
        Tested = Callable[[str, int], bool]
        identity = pin.SE3.Identity()
        scene: list[tuple[str, coal.CollisionGeometry, pin.SE3, Tested]] = []
        if cloud is not None:
            scene.append((_CLOUD, cloud, identity, lambda name, joint: not _is_hand(name)))
        if hand_cloud is not None:
            scene.append((_HAND_CLOUD, hand_cloud, identity, lambda name, joint: _is_hand(name)))
        if table is not None:
            if isinstance(table, TableSlab):
                shape, where = coal.Box(*(2.0 * table.half_extents)), pin.SE3(table.pose)
            else:
                shape, where = table_halfspace(table), identity

            def on_table(name: str, joint: int) -> bool:
                return joint >= _FIRST_TABLE_JOINT and (hand_on_table or not _is_hand(name))

            scene.append((_TABLE, shape, where, on_table))
        margins = [self_padding] * len(geom.collisionPairs)
        for name, shape, where, tested in scene:
            index = geom.addGeometryObject(pin.GeometryObject(name, 0, where, shape))
            for i, (link, joint) in enumerate(robot):
                if joint > 0 and tested(link, joint):
                    geom.addCollisionPair(pin.CollisionPair(i, index))
                    hand_and_table = name == _TABLE and _is_hand(link)
                    margins.append(hand_table if hand_and_table else self.padding)
        self._geom = geom
        self._data = self._model.createData()
        self._geom_data = pin.GeometryData(geom)
        for request, margin in zip(self._geom_data.collisionRequests, margins, strict=True):
            request.security_margin = margin
        # coal's functors keep raw pointers to the shapes: keep them alive with the checker.
        self._shapes = [s for _, s, _, _ in scene]
        self._lock = threading.Lock()
        self.checks = 0

    def is_valid(self, q: np.ndarray) -> bool:
        """Whether q (7,) is within the joint limits and collision-free (with the paddings)."""
        q = np.asarray(q, dtype=float)
        if not ((q >= params.WAM_LOWER).all() and (q <= params.WAM_UPPER).all()):
            return False
        return self.collision_free(q)

    def collision_free(self, q: np.ndarray) -> bool:
        """Whether q (7 floats, within the limits: not checked here) is collision-free."""
        with self._lock:
            self.checks += 1
            return not pin.computeCollisions(
                self._model, self._data, self._geom, self._geom_data, q, True
            )

    def contacts(self, q: np.ndarray) -> list[Contact]:
        """Every colliding pair at q (7,), for reasons a person can read."""
        q = np.asarray(q, dtype=float)
        with self._lock:
            pin.computeCollisions(self._model, self._data, self._geom, self._geom_data, q, False)
            objects = self._geom.geometryObjects
            return [
                Contact(objects[p.first].name, objects[p.second].name)
                for p, result in zip(
                    self._geom.collisionPairs, self._geom_data.collisionResults, strict=True
                )
                if result.isCollision()
            ]

    def why_invalid(self, q: np.ndarray) -> str:
        """A short reason q is invalid ('' if it is valid)."""
        q = np.asarray(q, dtype=float)
        out = np.flatnonzero((q < params.WAM_LOWER) | (q > params.WAM_UPPER))
        if len(out):
            return "outside the joint limits of " + ", ".join(f"J{j + 1}" for j in out)
        found = self.contacts(q)
        return "" if not found else "collides: " + "; ".join(str(c) for c in found[:3])

    def on_robot(self, points: np.ndarray, q: np.ndarray, margin: float) -> np.ndarray:
        """Mask (N,) of the points (N, 3) within `margin` of the robot's own shapes at q (7,):
        what a camera saw of the robot itself (the URDF's shapes are boxes and cylinders).
        Only the points in the box around the shapes' bounding spheres, and then in a shape's
        sphere, are tested against it: most of a scene's cloud lies far from the arm."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        mask = np.zeros(len(pts), dtype=bool)
        with self._lock:
            pin.updateGeometryPlacements(
                self._model, self._data, self._geom, self._geom_data, np.asarray(q, float)
            )
            shapes = [
                (self._geom.geometryObjects[k].geometry, self._geom_data.oMg[k])
                for k in range(self._n_robot)
            ]
        centres = np.array([placement.translation for _, placement in shapes])
        radii = np.array([_bounding_radius(shape, margin) for shape, _ in shapes])
        lo, hi = (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)
        candidates = np.flatnonzero(np.all((pts >= lo) & (pts <= hi), axis=1))
        sub = pts[candidates]
        near = ((sub[:, None, :] - centres[None]) ** 2).sum(axis=2) <= radii**2  # (M, shapes)
        for k in np.flatnonzero(near.any(axis=0)):
            shape, placement = shapes[k]
            idx = np.flatnonzero(near[:, k])
            local = (sub[idx] - placement.translation) @ placement.rotation
            if isinstance(shape, coal.Box):
                inside = np.all(np.abs(local) <= shape.halfSide + margin, axis=1)
            else:  # a coal.Cylinder (_bounding_radius refused any other shape)
                radial = np.hypot(local[:, 0], local[:, 1]) <= shape.radius + margin
                inside = radial & (np.abs(local[:, 2]) <= shape.halfLength + margin)
            mask[candidates[idx[inside]]] = True
        return mask

    def motion_valid(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        """Whether the straight joint-space motion q0 -> q1 is valid at `motion_resolution`."""
        a, b = np.asarray(q0, float), np.asarray(q1, float)
        steps = max(1, int(np.ceil(np.linalg.norm(b - a) / self.motion_resolution)))
        return all(self.is_valid(a + (b - a) * t) for t in np.linspace(0.0, 1.0, steps + 1)[1:])

    @property
    def motion_resolution(self) -> float:
        """Largest joint step (rad, Euclidean) between checked states: a link point moves about
        twice the padding at most between two of them, so every point between lies within the
        padding of a checked one."""
        return max(2.0 * self.padding, 1e-3) / REACH


def _bounding_radius(shape: coal.CollisionGeometry, margin: float) -> float:
    """The radius of the sphere about a box's or cylinder's centre that holds it grown by
    `margin` along each of its axes (as `on_robot` tests it)."""
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide + margin))
    if isinstance(shape, coal.Cylinder):
        return float(np.hypot(shape.radius + margin, shape.halfLength + margin))
    raise TypeError(f"no point test for a {type(shape).__name__}")


def _is_hand(name: str) -> bool:
    return name.startswith(_HAND_PREFIXES)
