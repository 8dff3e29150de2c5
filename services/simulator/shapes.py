"""Convex geometric primitives and the analytic tilings that make concave shapes out of them.

MuJoCo collides every geom as a convex body, so a bowl, a cup or a mug wall is a ring of thin
boxes (tiles) following the revolved profile; a curved banana is a chain of capsules. Sizes use
MuJoCo's conventions: box half-extents; sphere (r, 0, 0); capsule and cylinder (r, half-length, 0)
along the geom's local z; ellipsoid semi-axes. Orientations are quaternions [x, y, z, w].
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.simulator.errors import ObjectError

GEOM_KINDS = ("box", "sphere", "capsule", "cylinder", "ellipsoid", "mesh")

Vec3 = tuple[float, float, float]
#: A 3-vector argument: a sequence of floats or an array.
Point = Sequence[float] | np.ndarray
Quat = tuple[float, float, float, float]
IDENTITY_QUAT: Quat = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class GeomSpec:
    """One convex geom of an object, in the object's frame.

    `density_factor` weighs this geom's share of the object's mass (a hammer's steel head is
    heavier per volume than its wooden handle). `vertices` holds a mesh geom's points; MuJoCo
    collides their convex hull.
    """

    kind: str
    size: Vec3
    pos: Vec3 = (0.0, 0.0, 0.0)
    quat: Quat = IDENTITY_QUAT
    density_factor: float = 1.0
    vertices: tuple[Vec3, ...] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in GEOM_KINDS:
            raise ObjectError(f"unknown geom kind {self.kind!r}; expected one of {GEOM_KINDS}")
        if self.kind == "mesh":
            if self.vertices is None or len(self.vertices) < 4:
                raise ObjectError("a mesh geom needs at least 4 vertices")
        elif not all(np.isfinite(self.size)) or min(self.size[: _n_size(self.kind)]) <= 0.0:
            raise ObjectError(f"{self.kind} geom has a non-positive or non-finite size {self.size}")
        if not (np.all(np.isfinite(self.pos)) and np.all(np.isfinite(self.quat))):
            raise ObjectError("geom pose must be finite")

    @property
    def rotation(self) -> np.ndarray:
        """Rotation matrix (3, 3) of the geom in the object frame."""
        R: np.ndarray = Rotation.from_quat(self.quat).as_matrix()
        return R


def _n_size(kind: str) -> int:
    return {"box": 3, "sphere": 1, "capsule": 2, "cylinder": 2, "ellipsoid": 3, "mesh": 0}[kind]


def quat_from_matrix(R: np.ndarray) -> Quat:
    """[x, y, z, w] quaternion of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return (float(x), float(y), float(z), float(w))


def _v(p: Point) -> Vec3:
    return (float(p[0]), float(p[1]), float(p[2]))


def geom_volume(g: GeomSpec) -> float:
    """Volume of one geom in m^3 (a mesh: the volume of its convex hull)."""
    a, b, c = g.size
    if g.kind == "box":
        return 8.0 * a * b * c
    if g.kind == "sphere":
        return 4.0 / 3.0 * np.pi * a**3
    if g.kind == "capsule":
        return np.pi * a**2 * 2.0 * b + 4.0 / 3.0 * np.pi * a**3
    if g.kind == "cylinder":
        return np.pi * a**2 * 2.0 * b
    if g.kind == "ellipsoid":
        return 4.0 / 3.0 * np.pi * a * b * c
    from scipy.spatial import ConvexHull

    return float(ConvexHull(np.asarray(g.vertices)).volume)


def geom_support(g: GeomSpec, direction: np.ndarray, R: np.ndarray, p: np.ndarray) -> float:
    """Max of direction · x over the geom, its object placed at rotation R and position p."""
    d = np.asarray(direction, dtype=float)
    Rg = R @ g.rotation
    c = R @ np.asarray(g.pos) + p
    local = Rg.T @ d  # the direction in the geom's frame
    a, b, _ = g.size
    if g.kind == "box":
        return float(c @ d + np.abs(local) @ np.asarray(g.size))
    if g.kind == "sphere":
        return float(c @ d + a * np.linalg.norm(d))
    if g.kind == "capsule":
        return float(c @ d + b * abs(local[2]) + a * np.linalg.norm(d))
    if g.kind == "cylinder":
        return float(c @ d + b * abs(local[2]) + a * np.hypot(local[0], local[1]))
    if g.kind == "ellipsoid":
        return float(c @ d + np.linalg.norm(local * np.asarray(g.size)))
    verts = np.asarray(g.vertices) @ Rg.T + c
    return float(np.max(verts @ d))


def bounds(
    geoms: Sequence[GeomSpec], R: np.ndarray | None = None, p: np.ndarray | None = None
) -> np.ndarray:
    """Axis-aligned bounds [[xmin, ymin, zmin], [xmax, ymax, zmax]] of geoms placed at (R, p)."""
    R = np.eye(3) if R is None else R
    p = np.zeros(3) if p is None else p
    lo = [-max(geom_support(g, -e, R, p) for g in geoms) for e in np.eye(3)]
    hi = [max(geom_support(g, e, R, p) for g in geoms) for e in np.eye(3)]
    return np.array([lo, hi])


# --- primitives -----------------------------------------------------------------------------------


def box(
    half: Point,
    pos: Point = (0, 0, 0),
    R: np.ndarray | None = None,
    density_factor: float = 1.0,
) -> GeomSpec:
    """A box with half-extents `half`."""
    q = IDENTITY_QUAT if R is None else quat_from_matrix(R)
    return GeomSpec("box", _v(half), _v(pos), q, density_factor)


def sphere(radius: float, pos: Point = (0, 0, 0)) -> GeomSpec:
    """A sphere."""
    return GeomSpec("sphere", (float(radius), 0.0, 0.0), _v(pos))


def ellipsoid(radii: Point, pos: Point = (0, 0, 0)) -> GeomSpec:
    """An axis-aligned ellipsoid."""
    return GeomSpec("ellipsoid", _v(radii), _v(pos))


def cylinder(
    radius: float,
    half_length: float,
    pos: Point = (0, 0, 0),
    R: np.ndarray | None = None,
    density_factor: float = 1.0,
) -> GeomSpec:
    """A cylinder along the (rotated) z axis."""
    q = IDENTITY_QUAT if R is None else quat_from_matrix(R)
    return GeomSpec(
        "cylinder", (float(radius), float(half_length), 0.0), _v(pos), q, density_factor
    )


def segment(kind: str, radius: float, a: Point, b: Point, density_factor: float = 1.0) -> GeomSpec:
    """A capsule or cylinder of `radius` from point a to point b."""
    a_, b_ = np.asarray(a, float), np.asarray(b, float)
    axis = b_ - a_
    length = float(np.linalg.norm(axis))
    if length <= 0.0:
        raise ObjectError("segment end points coincide")
    R = _frame_with_z(axis / length)
    return GeomSpec(
        kind,
        (float(radius), length / 2, 0.0),
        _v((a_ + b_) / 2),
        quat_from_matrix(R),
        density_factor,
    )


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector z."""
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def mesh(vertices: np.ndarray) -> GeomSpec:
    """A convex mesh geom from points (MuJoCo collides their convex hull)."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
        raise ObjectError("mesh vertices must be a finite (N, 3) array")
    return GeomSpec("mesh", (0.0, 0.0, 0.0), vertices=tuple(_v(p) for p in v))


# --- analytic tilings ----------------------------------------------------------------------------


def revolved_wall(
    profile: Sequence[tuple[float, float]], thickness: float, n_tiles: int, phase: float = 0.0
) -> list[GeomSpec]:
    """Tiles (thin boxes) approximating the surface of revolution of a profile about z.

    `profile` is a list of (radius, z) points along the wall's mid-surface; each consecutive pair
    becomes a ring of `n_tiles` boxes, tilted to follow the wall's slope and slightly wider than
    the arc so neighbouring tiles overlap and leave no gaps for fingertips.
    """
    if n_tiles < 6 or thickness <= 0.0 or len(profile) < 2:
        raise ObjectError(
            "a revolved wall needs >= 6 tiles, positive thickness, >= 2 profile points"
        )
    tiles: list[GeomSpec] = []
    for (r0, z0), (r1, z1) in itertools.pairwise(profile):
        dr, dz = r1 - r0, z1 - z0
        seg = float(np.hypot(dr, dz))
        r_mid, z_mid = (r0 + r1) / 2, (z0 + z1) / 2
        half_width = max(r0, r1) * np.tan(np.pi / n_tiles) * 1.1 + thickness / 2
        tilt = np.arctan2(dr, dz)  # 0: vertical wall; positive: flaring outward going up
        for k in range(n_tiles):
            th = phase + 2 * np.pi * k / n_tiles
            radial = np.array([np.cos(th), np.sin(th), 0.0])
            tangent = np.array([-np.sin(th), np.cos(th), 0.0])
            along = np.sin(tilt) * radial + np.cos(tilt) * np.array([0, 0, 1.0])
            normal = np.cross(tangent, along)
            R = np.column_stack([normal, tangent, along])
            pos = r_mid * radial + np.array([0, 0, z_mid])
            tiles.append(box((thickness / 2, half_width, seg / 2 + thickness / 4), pos, R))
    return tiles


def capsule_chain(points: np.ndarray, radius: float) -> list[GeomSpec]:
    """Capsules joining consecutive points (a curved tube: a banana, a mug handle, a ring)."""
    pts = np.asarray(points, dtype=float)
    return [segment("capsule", radius, a, b) for a, b in itertools.pairwise(pts)]


def arc_points(
    radius: float,
    start: float,
    stop: float,
    n: int,
    plane: str = "xz",
    centre: Sequence[float] = (0, 0, 0),
) -> np.ndarray:
    """n points on a circular arc in the xy or xz plane, angles in radians."""
    t = np.linspace(start, stop, n)
    c = np.asarray(centre, dtype=float)
    if plane == "xz":
        offsets = np.column_stack([radius * np.cos(t), np.zeros(n), radius * np.sin(t)])
    else:
        offsets = np.column_stack([radius * np.cos(t), radius * np.sin(t), np.zeros(n)])
    points: np.ndarray = c + offsets
    return points
