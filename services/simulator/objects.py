"""A library of procedurally generated, randomised objects, and objects from users' meshes.

Every class builder draws its size, density, friction and resting orientation from a numpy
Generator, so an object is reproducible from the Generator's state. Concave shapes are unions
of convex geoms (shapes.py). The paper trains on plates, bowls and wooden blocks and tests on
novel classes; both sets are named here, beside procedural random objects to train on too.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.simulator import shapes
from stair_grasp.simulator.errors import ObjectError
from stair_grasp.simulator.shapes import GeomSpec, Quat

TRAIN_CLASSES = ("plate", "bowl", "block")
#: Random unions of convex primitives (Tobin et al., 2018), random columns of them standing up,
#: and random slender ones lying flat: classes to train on beside the paper's, to widen the
#: shapes a classifier learns from (the paper's plates, bowls and blocks all lie low), none of
#: them a novel class. `stair-grasp train` draws the first by default; the columns and the
#: slender ones did not help (lab.training.DEFAULT_CLASSES, docs/measurements.md).
PROCEDURAL_CLASSES = ("procedural", "column", "slender")
NOVEL_CLASSES = (
    "mug",
    "cup",
    "can",
    "bottle",
    "box",
    "ball",
    "hammer",
    "spatula",
    "duck",
    "banana",
    "marker",
    "ring",
    "stapler",
)
ALL_CLASSES = TRAIN_CLASSES + PROCEDURAL_CLASSES + NOVEL_CLASSES

#: Objects lighter or heavier than this are clipped into the range (kg).
MASS_RANGE = (0.02, 1.5)
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")


@dataclass(frozen=True)
class ObjectSpec:
    """An object: class, convex geoms in its own frame, total mass (kg), sliding friction, colour.

    `rest_quat` ([x, y, z, w]) is the orientation it is laid down in before a random yaw.
    """

    name: str
    class_name: str
    geoms: tuple[GeomSpec, ...]
    mass: float
    friction: float
    rgba: tuple[float, float, float, float]
    rest_quat: Quat = shapes.IDENTITY_QUAT

    def __post_init__(self) -> None:
        if not self.geoms:
            raise ObjectError(f"object {self.name!r} has no geoms")
        if not (np.isfinite(self.mass) and self.mass > 0.0):
            raise ObjectError(f"object {self.name!r} needs a positive mass, got {self.mass}")
        if not (np.isfinite(self.friction) and self.friction > 0.0):
            raise ObjectError(
                f"object {self.name!r} needs a positive friction, got {self.friction}"
            )

    def geom_masses(self) -> np.ndarray:
        """Each geom's share of the mass, by volume times its density factor, shape (n_geoms,)."""
        w = np.array([shapes.geom_volume(g) * g.density_factor for g in self.geoms])
        masses: np.ndarray = self.mass * w / w.sum()
        return masses

    def bounds(self, R: np.ndarray | None = None) -> np.ndarray:
        """Axis-aligned bounds (2, 3) of the object rotated by R about its origin."""
        return shapes.bounds(self.geoms, R)


@dataclass(frozen=True)
class _Draw:
    """What a class builder returns: geoms, density (kg/m^3), friction, colour, rest pose."""

    geoms: list[GeomSpec]
    density: float
    friction: float
    rgba: tuple[float, float, float, float]
    rest: Rotation


_UP = Rotation.identity()
_ON_SIDE = Rotation.from_euler("x", np.pi / 2)
_FLAT_Y = Rotation.from_euler("y", np.pi / 2)


def _colour(rng: np.random.Generator, base: Sequence[float]) -> tuple[float, float, float, float]:
    c = np.clip(np.asarray(base) + rng.uniform(-0.08, 0.08, 3), 0.0, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]), 1.0)


def _any_face_down(rng: np.random.Generator) -> Rotation:
    return Rotation.create_group("O")[int(rng.integers(24))]


def _disc(radius: float, half_thickness: float, z: float) -> GeomSpec:
    return shapes.cylinder(radius, half_thickness, (0.0, 0.0, z))


# --- training classes -------------------------------------------------------------------------


def _plate(rng: np.random.Generator) -> _Draw:
    R = rng.uniform(0.09, 0.13)
    h = rng.uniform(0.015, 0.028)
    base_r = R * rng.uniform(0.55, 0.7)
    t = 0.005
    geoms = [_disc(base_r, t / 2, t / 2)]
    geoms += shapes.revolved_wall([(base_r, t), (R, h)], t, 24)
    return _Draw(
        geoms,
        rng.uniform(1800, 2500),
        rng.uniform(0.35, 0.6),
        _colour(rng, (0.92, 0.92, 0.88)),
        _UP,
    )


def _bowl(rng: np.random.Generator) -> _Draw:
    R = rng.uniform(0.06, 0.09)
    depth = rng.uniform(0.05, 0.08)
    base_r = R * rng.uniform(0.4, 0.5)
    t = 0.005
    u = np.linspace(0.0, 1.0, 4)
    profile = [
        (base_r + (R - base_r) * np.sin(s * np.pi / 2), t + depth * (1 - np.cos(s * np.pi / 2)))
        for s in u
    ]
    geoms = [_disc(base_r, t / 2, t / 2), *shapes.revolved_wall(profile, t, 18)]
    return _Draw(
        geoms, rng.uniform(1500, 2400), rng.uniform(0.35, 0.6), _colour(rng, (0.75, 0.4, 0.25)), _UP
    )


def _block(rng: np.random.Generator) -> _Draw:
    half = rng.uniform(0.02, 0.055, 3)
    return _Draw(
        [shapes.box(half)],
        rng.uniform(450, 800),
        rng.uniform(0.4, 0.7),
        _colour(rng, (0.72, 0.55, 0.35)),
        _any_face_down(rng),
    )


#: A procedural object's primitive kinds, and the range of each half-extent or radius (m).
_PRIMITIVES = ("box", "cylinder", "capsule", "sphere", "ellipsoid", "mesh")
_PRIMITIVE_HALF = (0.006, 0.045)


def _moved(g: GeomSpec, offset: np.ndarray) -> GeomSpec:
    x, y, z = np.asarray(g.pos) + offset
    return replace(g, pos=(float(x), float(y), float(z)))


def _primitive(rng: np.random.Generator, centre: np.ndarray) -> GeomSpec:
    """One convex primitive of a random kind, size and orientation, centred at `centre`."""
    kind = _PRIMITIVES[int(rng.integers(len(_PRIMITIVES)))]
    half = rng.uniform(*_PRIMITIVE_HALF, 3)
    R = Rotation.random(random_state=rng).as_matrix()
    if kind == "box":
        return shapes.box(half, centre, R)
    if kind == "sphere":
        return shapes.sphere(half[0], centre)
    if kind in ("cylinder", "capsule"):
        axis = R[:, 2] * half[1]
        return shapes.segment(kind, min(half[0], 0.04), centre - axis, centre + axis)
    if kind == "ellipsoid":
        g = shapes.ellipsoid(half, centre)
        return replace(g, quat=shapes.quat_from_matrix(R))
    directions = rng.normal(size=(12, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return _moved(shapes.mesh(directions * half), centre)


def _inner_point(g: GeomSpec, rng: np.random.Generator) -> np.ndarray:
    """A random point inside the convex geom g, 30 to 90 % of the way from its centre to its
    surface (in the object's frame)."""
    u = rng.uniform(0.3, 0.9)
    d = rng.normal(size=3)
    size = np.asarray(g.size)
    if g.kind == "box":
        local = size * d / np.max(np.abs(d)) * u
    elif g.kind in ("sphere", "ellipsoid"):
        local = (size if g.kind == "ellipsoid" else size[0]) * d / np.linalg.norm(d) * u
    elif g.kind in ("cylinder", "capsule"):
        radial = d[:2] / np.linalg.norm(d[:2]) * size[0] * u
        local = np.array([*radial, size[1] * rng.uniform(-0.9, 0.9)])
    else:
        vertices = np.asarray(g.vertices)
        middle = vertices.mean(axis=0)
        local = middle + u * (vertices[int(rng.integers(len(vertices)))] - middle)
    point: np.ndarray = np.asarray(g.pos) + g.rotation @ local
    return point


def _random_physics(
    rng: np.random.Generator, geoms: list[GeomSpec], rest: Rotation | None = None
) -> _Draw:
    """A procedural object: its geoms centred on their bounds, a density (200-1200 kg/m^3),
    friction (0.3-1.0) and colour drawn at random, and `rest` (None: any orientation, drawn
    last)."""
    centre = shapes.bounds(geoms).mean(axis=0)
    density, friction = rng.uniform(200, 1200), rng.uniform(0.3, 1.0)
    rgba = _colour(rng, rng.uniform(0.15, 0.85, 3).tolist())
    return _Draw(
        [_moved(g, -centre) for g in geoms],
        density,
        friction,
        rgba,
        Rotation.random(random_state=rng) if rest is None else rest,
    )


def _procedural(rng: np.random.Generator) -> _Draw:
    """Tobin et al. (2018)'s random objects: a union of one to four convex primitives, each
    centred inside one before it so that they overlap, laid in any orientation (the settling
    finds a stable one)."""
    geoms = [_primitive(rng, np.zeros(3))]
    for _ in range(int(rng.integers(0, 4))):
        parent = geoms[int(rng.integers(len(geoms)))]
        geoms.append(_primitive(rng, _inner_point(parent, rng)))
    return _random_physics(rng, geoms)


#: A column's piece kinds above its flat-bottomed base, its height and each piece's half-width (m).
_COLUMN_PIECES = ("box", "cylinder", "ellipsoid")
_COLUMN_HEIGHT = (0.09, 0.22)
_COLUMN_HALF_WIDTH = (0.015, 0.045)


def _column_piece(kind: str, half_width: np.ndarray, height: float, z: float) -> GeomSpec:
    """A convex piece of a column: `height` tall, its bottom at z, about the z axis."""
    centre = (0.0, 0.0, z + height / 2)
    if kind == "box":
        return shapes.box((*half_width, height / 2), centre)
    if kind == "cylinder":
        return shapes.cylinder(float(half_width[0]), height / 2, centre)
    return shapes.ellipsoid((*half_width, height / 2), centre)


def _column(rng: np.random.Generator) -> _Draw:
    """A random column: a box or cylinder base with up to two more convex pieces stacked on it,
    taller than wide, stood upright (settling topples the ones that cannot stand). Pieces of an
    ellipsoid's kind meet the piece below at a point, so each piece overlaps the one below it by
    a fifth of its height."""
    n = int(rng.integers(1, 4))
    heights = np.maximum(rng.dirichlet(np.ones(n)) * rng.uniform(*_COLUMN_HEIGHT), 0.02)
    geoms, z = [], 0.0
    for k, h in enumerate(heights):
        kinds = _COLUMN_PIECES[:2] if k == 0 else _COLUMN_PIECES
        kind = kinds[int(rng.integers(len(kinds)))]
        geoms.append(_column_piece(kind, rng.uniform(*_COLUMN_HALF_WIDTH, 2), float(h), z))
        z += 0.8 * float(h)
    return _random_physics(rng, geoms, Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)))


#: A slender object's piece kinds, and each piece's cross-section half-width and half-length (m).
_SLENDER_PIECES = ("capsule", "cylinder", "box")
_SLENDER_HALF_WIDTH = (0.006, 0.016)
_SLENDER_HALF_LENGTH = (0.035, 0.08)


def _slender_piece(
    rng: np.random.Generator, start: np.ndarray, heading: float
) -> tuple[GeomSpec, np.ndarray]:
    """A long thin convex piece lying flat, from `start` along `heading` (rad in the table's
    plane), of a random kind, size and density factor (1-4: a metal head, a hollow handle);
    and its other end."""
    kind = _SLENDER_PIECES[int(rng.integers(len(_SLENDER_PIECES)))]
    half_width, half_length = rng.uniform(*_SLENDER_HALF_WIDTH), rng.uniform(*_SLENDER_HALF_LENGTH)
    direction = np.array([np.cos(heading), np.sin(heading), 0.0])
    end = start + 2.0 * half_length * direction
    factor = float(rng.uniform(1.0, 4.0))
    if kind == "box":
        half = (half_length, half_width, half_width * rng.uniform(0.3, 1.0))
        R = Rotation.from_euler("z", heading).as_matrix()
        return shapes.box(half, (start + end) / 2, R, density_factor=factor), end
    return shapes.segment(kind, half_width, start, end, density_factor=factor), end


def _slender(rng: np.random.Generator) -> _Draw:
    """A random slender object lying flat (a tool, a utensil, a pen: the procedural objects'
    pieces are at most 9 cm long): one to three long thin pieces, each starting somewhere along
    the one before and turning by up to 90 degrees in the table's plane."""
    start, heading = np.zeros(3), 0.0
    piece, end = _slender_piece(rng, start, heading)
    geoms = [piece]
    for _ in range(int(rng.integers(0, 3))):
        start = start + rng.uniform(0.2, 1.0) * (end - start)
        heading += rng.uniform(-np.pi / 2, np.pi / 2)
        piece, end = _slender_piece(rng, start, heading)
        geoms.append(piece)
    return _random_physics(rng, geoms, _UP)


# --- novel classes ------------------------------------------------------------------------------


def _vessel(r_bottom: float, r_top: float, height: float, t: float, n_tiles: int) -> list[GeomSpec]:
    """An open vessel: a bottom disc and a straight (possibly tapered) wall."""
    return [
        _disc(r_bottom, t / 2, t / 2),
        *shapes.revolved_wall([(r_bottom, t), (r_top, height)], t, n_tiles),
    ]


def _mug(rng: np.random.Generator) -> _Draw:
    r = rng.uniform(0.035, 0.048)
    h = rng.uniform(0.08, 0.11)
    t = 0.005
    geoms = _vessel(r, r, h, t, 16)
    arc = shapes.arc_points(h * 0.3, -1.4, 1.4, 6, "xz", (r + 0.008, 0.0, h / 2))
    geoms += shapes.capsule_chain(arc, 0.006)
    return _Draw(
        geoms, rng.uniform(1300, 1900), rng.uniform(0.35, 0.6), _colour(rng, (0.2, 0.35, 0.7)), _UP
    )


def _cup(rng: np.random.Generator) -> _Draw:
    r_bottom = rng.uniform(0.024, 0.032)
    r_top = r_bottom + rng.uniform(0.008, 0.016)
    h = rng.uniform(0.07, 0.12)
    geoms = _vessel(r_bottom, r_top, h, 0.004, 16)
    return _Draw(
        geoms, rng.uniform(600, 1200), rng.uniform(0.4, 0.7), _colour(rng, (0.9, 0.85, 0.7)), _UP
    )


def _can(rng: np.random.Generator) -> _Draw:
    g = shapes.cylinder(rng.uniform(0.03, 0.042), rng.uniform(0.05, 0.075))
    rest = _ON_SIDE if rng.random() < 0.3 else _UP
    return _Draw(
        [g], rng.uniform(600, 1000), rng.uniform(0.3, 0.5), _colour(rng, (0.75, 0.1, 0.1)), rest
    )


def _bottle(rng: np.random.Generator) -> _Draw:
    r = rng.uniform(0.028, 0.042)
    hb = rng.uniform(0.06, 0.095)
    rn = rng.uniform(0.011, 0.015)
    shoulder = rng.uniform(0.02, 0.035)
    neck = rng.uniform(0.015, 0.025)
    ring = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    circle = np.column_stack([np.cos(ring), np.sin(ring), np.zeros_like(ring)])
    frustum = np.vstack([circle * r + [0, 0, hb], circle * rn + [0, 0, hb + shoulder]])
    geoms = [
        shapes.cylinder(r, hb),
        shapes.mesh(frustum),
        shapes.cylinder(rn, neck, (0.0, 0.0, hb + shoulder + neck)),
        shapes.cylinder(rn + 0.002, 0.008, (0.0, 0.0, hb + shoulder + 2 * neck)),
    ]
    rest = _ON_SIDE if rng.random() < 0.4 else _UP
    return _Draw(
        geoms, rng.uniform(300, 900), rng.uniform(0.35, 0.6), _colour(rng, (0.3, 0.7, 0.4)), rest
    )


def _box(rng: np.random.Generator) -> _Draw:
    half = np.array([rng.uniform(0.03, 0.09), rng.uniform(0.02, 0.045), rng.uniform(0.05, 0.11)])
    return _Draw(
        [shapes.box(half)],
        rng.uniform(100, 400),
        rng.uniform(0.35, 0.6),
        _colour(rng, (0.85, 0.7, 0.2)),
        _any_face_down(rng),
    )


def _ball(rng: np.random.Generator) -> _Draw:
    return _Draw(
        [shapes.sphere(rng.uniform(0.03, 0.06))],
        rng.uniform(100, 700),
        rng.uniform(0.6, 1.0),
        _colour(rng, (0.9, 0.5, 0.1)),
        _UP,
    )


def _hammer(rng: np.random.Generator) -> _Draw:
    L = rng.uniform(0.13, 0.17)
    w = rng.uniform(0.011, 0.015)
    head_half = rng.uniform(0.045, 0.06)
    head_w = rng.uniform(0.012, 0.017)
    geoms = [
        shapes.box((L, w, w * 0.8)),
        shapes.box((head_w, head_half, head_w), (L + head_w, 0.0, 0.0), density_factor=8.0),
    ]

    return _Draw(
        geoms, rng.uniform(500, 800), rng.uniform(0.4, 0.6), _colour(rng, (0.55, 0.4, 0.25)), _UP
    )


def _spatula(rng: np.random.Generator) -> _Draw:
    L = rng.uniform(0.08, 0.1)
    blade = np.array([rng.uniform(0.04, 0.05), rng.uniform(0.03, 0.04), 0.003])
    geoms = [
        shapes.segment("capsule", rng.uniform(0.008, 0.011), (-L, 0, 0), (L, 0, 0)),
        shapes.box(blade, (L + blade[0], 0.0, 0.0)),
    ]
    return _Draw(
        geoms, rng.uniform(700, 1200), rng.uniform(0.4, 0.7), _colour(rng, (0.15, 0.15, 0.15)), _UP
    )


def _duck(rng: np.random.Generator) -> _Draw:
    s = rng.uniform(0.8, 1.3)
    geoms = [
        shapes.ellipsoid(np.array([0.05, 0.036, 0.03]) * s),
        shapes.sphere(0.023 * s, np.array([0.03, 0.0, 0.04]) * s),
        shapes.ellipsoid(np.array([0.015, 0.01, 0.005]) * s, np.array([0.058, 0.0, 0.038]) * s),
    ]

    return _Draw(
        geoms, rng.uniform(150, 500), rng.uniform(0.7, 1.1), _colour(rng, (0.95, 0.85, 0.1)), _UP
    )


def _banana(rng: np.random.Generator) -> _Draw:
    bend = rng.uniform(0.10, 0.14)
    span = rng.uniform(1.3, 1.8)
    pts = shapes.arc_points(bend, -span / 2, span / 2, 6, "xy", (-bend, 0.0, 0.0))
    return _Draw(
        shapes.capsule_chain(pts, rng.uniform(0.015, 0.019)),
        rng.uniform(800, 1000),
        rng.uniform(0.5, 0.8),
        _colour(rng, (0.95, 0.85, 0.2)),
        _UP,
    )


def _marker(rng: np.random.Generator) -> _Draw:
    L = rng.uniform(0.05, 0.065)
    g = shapes.segment("capsule", rng.uniform(0.008, 0.011), (0, 0, -L), (0, 0, L))
    return _Draw(
        [g], rng.uniform(500, 900), rng.uniform(0.35, 0.6), _colour(rng, (0.1, 0.2, 0.8)), _FLAT_Y
    )


def _ring(rng: np.random.Generator) -> _Draw:
    pts = shapes.arc_points(rng.uniform(0.04, 0.06), 0.0, 2 * np.pi, 11, "xy")
    return _Draw(
        shapes.capsule_chain(pts, rng.uniform(0.01, 0.015)),
        rng.uniform(200, 900),
        rng.uniform(0.6, 1.0),
        _colour(rng, (0.8, 0.2, 0.6)),
        _UP,
    )


def _stapler(rng: np.random.Generator) -> _Draw:
    L = rng.uniform(0.07, 0.09)
    w = rng.uniform(0.018, 0.024)
    geoms = [
        shapes.box((L, w, 0.01)),
        shapes.box((L * 0.95, w * 0.8, 0.012), (0.0, 0.0, 0.024), density_factor=1.5),
    ]

    return _Draw(
        geoms, rng.uniform(800, 1500), rng.uniform(0.4, 0.6), _colour(rng, (0.3, 0.3, 0.35)), _UP
    )


_BUILDERS: dict[str, Callable[[np.random.Generator], _Draw]] = {
    "plate": _plate,
    "bowl": _bowl,
    "block": _block,
    "procedural": _procedural,
    "column": _column,
    "slender": _slender,
    "mug": _mug,
    "cup": _cup,
    "can": _can,
    "bottle": _bottle,
    "box": _box,
    "ball": _ball,
    "hammer": _hammer,
    "spatula": _spatula,
    "duck": _duck,
    "banana": _banana,
    "marker": _marker,
    "ring": _ring,
    "stapler": _stapler,
}


def make_object(class_name: str, rng: np.random.Generator, name: str | None = None) -> ObjectSpec:
    """A random object of a class; the same Generator state gives the same object."""
    builder = _BUILDERS.get(class_name)
    if builder is None:
        raise ObjectError(f"unknown object class {class_name!r}; known: {', '.join(ALL_CLASSES)}")
    d = builder(rng)
    x, y, z, w = d.rest.as_quat()
    rest = (float(x), float(y), float(z), float(w))
    mass = _mass(d.geoms, d.density)
    return ObjectSpec(
        name or class_name, class_name, tuple(d.geoms), mass, float(d.friction), d.rgba, rest
    )


def redraw_physics(obj: ObjectSpec, rng: np.random.Generator) -> ObjectSpec:
    """The object's shape with the mass and friction of a fresh draw of its class: what no
    camera sees of it. An object of no generated class (a user's mesh) is returned as it is."""
    builder = _BUILDERS.get(obj.class_name)
    if builder is None:
        return obj
    d = builder(rng)
    return replace(obj, mass=_mass(obj.geoms, d.density), friction=float(d.friction))


def _mass(geoms: Sequence[GeomSpec], density: float) -> float:
    """The mass (kg) of geoms of `density` (kg/m^3, scaled by each geom's factor), in MASS_RANGE."""
    volume = sum(shapes.geom_volume(g) * g.density_factor for g in geoms)
    return float(np.clip(density * volume, *MASS_RANGE))


def random_object(
    rng: np.random.Generator, classes: Sequence[str] = ALL_CLASSES, name: str | None = None
) -> ObjectSpec:
    """An object of a class drawn uniformly from `classes`."""
    if not classes:
        raise ObjectError("no object classes to draw from")
    return make_object(classes[int(rng.integers(len(classes)))], rng, name)


def object_from_mesh(
    path: str | Path | Sequence[str | Path],
    mass: float,
    friction: float = 0.5,
    class_name: str = "user",
    name: str | None = None,
    scale: float = 1.0,
    split: bool = False,
) -> ObjectSpec:
    """An object from a user's mesh file(s) (OBJ, STL, PLY, ...), loaded with trimesh.

    One path: the object is its convex hull, or with `split=True` the convex hulls of the
    file's separate bodies (a convex decomposition the user made, e.g. with CoACD or V-HACD, saved
    as one file). Several paths: one convex part per file. The frame's origin is put at the
    centre of the parts' bounding box; units are metres times `scale`.
    """
    import trimesh

    paths = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
    if not paths:
        raise ObjectError("no mesh files given")
    parts: list[np.ndarray] = []
    for p in paths:
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise ObjectError(f"{p}: unsupported mesh type; expected one of {MESH_SUFFIXES}")
        try:
            loaded = trimesh.load(p, force="mesh")
        except (OSError, ValueError) as exc:
            raise ObjectError(f"{p}: cannot read mesh: {exc}") from exc
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.vertices) < 4:
            raise ObjectError(f"{p}: no usable mesh (need at least 4 vertices)")
        bodies = loaded.split(only_watertight=False) if split else [loaded]
        parts += [
            np.asarray(b.convex_hull.vertices) * scale for b in bodies if len(b.vertices) >= 4
        ]
    centre = (np.min([q.min(0) for q in parts], 0) + np.max([q.max(0) for q in parts], 0)) / 2
    geoms = tuple(shapes.mesh(q - centre) for q in parts)
    return ObjectSpec(
        name or paths[0].stem, class_name, geoms, float(mass), float(friction), (0.6, 0.6, 0.6, 1.0)
    )
