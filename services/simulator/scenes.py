"""Scenes: objects laid on the table, settled by physics, reproducible from a seed, saved as JSON.

A single-object scene puts one random object in the workspace; a clutter scene puts more than
five objects close together (touching or piled where they do not fit side by side). Objects are
laid down in their class's resting orientation under a random yaw, dropped a few millimetres and
left to settle in MuJoCo; the settled poses are what a scene holds.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.simulator import physics
from stair_grasp.simulator.errors import ObjectsLeftError, SceneError, SimulatorError
from stair_grasp.simulator.objects import ALL_CLASSES, ObjectSpec, make_object
from stair_grasp.simulator.physics import Table
from stair_grasp.simulator.shapes import GeomSpec, Quat, Vec3

log = logging.getLogger(__name__)

SCENE_FORMAT = "stair.sim.scene"
SCENE_VERSION = 1
#: Where objects are laid, in `base` (metres).
WORKSPACE_X = (0.40, 0.75)
WORKSPACE_Y = (-0.30, 0.30)
CLUTTER_MIN_OBJECTS = 6
#: How many times a scene is drawn again when too few objects stay on the table.
SCENE_ATTEMPTS = 5
#: How far outside the workspace a settled object may end up and still be kept (m).
WORKSPACE_MARGIN = 0.05
SETTLE_MIN_TIME = 0.3
SETTLE_MAX_TIME = 3.0
SETTLE_SPEED = 0.005  # m/s and rad/s below which an object counts as at rest
SETTLE_CHECKS = 4  # consecutive 50 ms checks at rest


@dataclass(frozen=True)
class PlacedObject:
    """An object and its pose in `base`: position (m) and quaternion [x, y, z, w]."""

    obj: ObjectSpec
    position: Vec3
    quaternion: Quat

    @property
    def body_name(self) -> str:
        return f"obj_{self.obj.name}"


@dataclass(frozen=True)
class Scene:
    """A table and the objects on it; `seed` and `kind` record how it was made."""

    objects: tuple[PlacedObject, ...]
    table: Table = field(default_factory=Table)
    seed: int | None = None
    kind: str = "custom"

    def __post_init__(self) -> None:
        names = [p.obj.name for p in self.objects]
        if len(set(names)) != len(names):
            raise SceneError(f"object names in a scene must be unique: {names}")


def _drop_height(obj: ObjectSpec, R: np.ndarray, table: Table) -> float:
    """Origin height that puts the object's lowest point 2 mm above the table."""
    return table.top_z + 0.002 - float(obj.bounds(R)[0, 2])


def _random_rotation(obj: ObjectSpec, rng: np.random.Generator) -> Rotation:
    return Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)) * Rotation.from_quat(obj.rest_quat)


def _placed(obj: ObjectSpec, rot: Rotation, xy: np.ndarray, z: float) -> PlacedObject:
    x, y, zq, w = rot.as_quat()
    quat = (float(x), float(y), float(zq), float(w))
    return PlacedObject(obj, (float(xy[0]), float(xy[1]), z), quat)


def single_object_scene(
    seed: int, classes: Sequence[str] = ALL_CLASSES, table: Table | None = None, settle: bool = True
) -> Scene:
    """One random object of one of `classes`, laid at a random place in the workspace.

    An object that leaves the workspace while settling (one that topples and rolls away) is
    drawn again, from the same Generator, up to SCENE_ATTEMPTS times.
    """
    if not classes:
        raise SceneError("no object classes to draw from")
    rng = np.random.default_rng(seed)
    table = table or Table()
    for _ in range(SCENE_ATTEMPTS):
        scene = Scene((_lay_single(rng, classes, table),), table, seed, "single")
        if not settle:
            return scene
        try:
            return settle_scene(scene)
        except ObjectsLeftError:
            continue
    raise SceneError(f"seed {seed}: no object stayed on the table in {SCENE_ATTEMPTS} draws")


def _origin_range(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The x, y range of origins that keep bounds b (relative to the origin) in the workspace;
    where the object is wider than the workspace, its lower end."""
    lo = np.array([WORKSPACE_X[0], WORKSPACE_Y[0]]) - b[0, :2]
    return lo, np.maximum(lo, np.array([WORKSPACE_X[1], WORKSPACE_Y[1]]) - b[1, :2])


def _lay_single(rng: np.random.Generator, classes: Sequence[str], table: Table) -> PlacedObject:
    cls = classes[int(rng.integers(len(classes)))]
    obj = make_object(cls, rng, name=f"{cls}_0")
    rot = _random_rotation(obj, rng)
    b = obj.bounds(rot.as_matrix())
    xy = rng.uniform(*_origin_range(b))
    return _placed(obj, rot, xy, _drop_height(obj, rot.as_matrix(), table))


def clutter_scene(
    seed: int,
    n_objects: int = 7,
    classes: Sequence[str] = ALL_CLASSES,
    table: Table | None = None,
    settle: bool = True,
) -> Scene:
    """`n_objects` (more than five) random objects close together around a random centre.

    Each object goes to a random point of a small patch; where its footprint would overlap the
    ones already laid, it is raised above them and dropped. Objects that settle outside the
    workspace are dropped, and the scene is drawn again (from the same Generator) until at least
    CLUTTER_MIN_OBJECTS stay.
    """
    if n_objects < CLUTTER_MIN_OBJECTS:
        raise SceneError(f"clutter needs at least {CLUTTER_MIN_OBJECTS} objects, got {n_objects}")
    if not classes:
        raise SceneError("no object classes to draw from")
    rng = np.random.default_rng(seed)
    table = table or Table()
    for _ in range(SCENE_ATTEMPTS):
        scene = Scene(_lay_clutter(rng, n_objects, classes, table), table, seed, "clutter")
        if not settle:
            return scene
        try:
            scene = settle_scene(scene)
        except ObjectsLeftError:
            continue
        if len(scene.objects) >= CLUTTER_MIN_OBJECTS:
            return scene
    raise SceneError(f"seed {seed}: no clutter of {CLUTTER_MIN_OBJECTS}+ objects stayed in place")


def _overlaps(xy: np.ndarray, b: np.ndarray, other: np.ndarray) -> bool:
    """Whether object bounds b moved to xy overlap the world bounds `other` seen from above."""
    return bool(np.all(xy + b[0, :2] < other[1, :2]) and np.all(xy + b[1, :2] > other[0, :2]))


def _lay_clutter(
    rng: np.random.Generator, n_objects: int, classes: Sequence[str], table: Table
) -> tuple[PlacedObject, ...]:
    centre = np.array([rng.uniform(0.52, 0.63), rng.uniform(-0.12, 0.12)])
    placed: list[PlacedObject] = []
    boxes: list[np.ndarray] = []  # world bounds of what is laid so far
    for i in range(n_objects):
        cls = classes[int(rng.integers(len(classes)))]
        obj = make_object(cls, rng, name=f"{cls}_{i}")
        rot = _random_rotation(obj, rng)
        b = obj.bounds(rot.as_matrix())
        lo, hi = _origin_range(b)
        for attempt in range(40):  # a free spot near the centre, looking wider as tries fail
            half = 0.06 + 0.0025 * attempt
            xy = np.clip(centre + rng.uniform(-half, half, 2), lo, hi)
            if not any(_overlaps(xy, b, other) for other in boxes):
                break
        z = _drop_height(obj, rot.as_matrix(), table)
        for other in boxes:  # no free spot: raise it above every box whose footprint it overlaps
            if _overlaps(xy, b, other):
                z = max(z, other[1, 2] + 0.005 - b[0, 2])
        placed.append(_placed(obj, rot, xy, z))
        boxes.append(b + np.array([xy[0], xy[1], z]))
    return tuple(placed)


def build_spec(scene: Scene, model_name: str = "scene") -> mujoco.MjSpec:
    """A MjSpec of the table and the scene's objects (free bodies) with the shared options."""
    spec = physics.new_spec(model_name)
    physics.add_table(spec, scene.table)
    for p in scene.objects:
        physics.add_object(spec, p.obj, p.position, p.quaternion, p.body_name)
    return spec


def settle_scene(scene: Scene, max_time: float = SETTLE_MAX_TIME) -> Scene:
    """Let the objects fall and come to rest; drop those that leave the workspace (a new Scene)."""
    model = physics.compile_spec(build_spec(scene, "settle"))
    data = mujoco.MjData(model)
    steps_per_check, still = 25, 0
    while data.time < max_time:
        mujoco.mj_step(model, data, steps_per_check)
        resting = np.max(np.abs(data.qvel), initial=0.0) < SETTLE_SPEED
        still = still + 1 if resting else 0  # at rest for several checks: not a rocking turn
        if still >= SETTLE_CHECKS and data.time >= SETTLE_MIN_TIME:
            break
    kept: list[PlacedObject] = []
    for p in scene.objects:
        pos, quat = physics.free_joint_pose(model, data, p.body_name)
        if pos[2] < scene.table.top_z - WORKSPACE_MARGIN or not _in_workspace(pos):
            log.info("scene %s: %s left the workspace while settling", scene.seed, p.obj.name)
            continue
        kept.append(replace(p, position=pos, quaternion=quat))
    if not kept:
        raise ObjectsLeftError(f"scene {scene.seed}: every object left the workspace as it settled")
    return replace(scene, objects=tuple(kept))


def _in_workspace(pos: Vec3) -> bool:
    m = WORKSPACE_MARGIN
    in_x = WORKSPACE_X[0] - m < pos[0] < WORKSPACE_X[1] + m
    return in_x and WORKSPACE_Y[0] - m < pos[1] < WORKSPACE_Y[1] + m


# --- JSON ---------------------------------------------------------------------------------------


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """A JSON-ready dict of a scene (format stair.sim.scene, version 1)."""
    return {
        "format": SCENE_FORMAT,
        "version": SCENE_VERSION,
        "seed": scene.seed,
        "kind": scene.kind,
        "table": asdict(scene.table),
        "objects": [
            {
                "name": p.obj.name,
                "class_name": p.obj.class_name,
                "mass": p.obj.mass,
                "friction": p.obj.friction,
                "rgba": list(p.obj.rgba),
                "rest_quat": list(p.obj.rest_quat),
                "position": list(p.position),
                "quaternion": list(p.quaternion),
                "geoms": [_geom_to_dict(g) for g in p.obj.geoms],
            }
            for p in scene.objects
        ],
    }


def _geom_to_dict(g: GeomSpec) -> dict[str, Any]:
    d: dict[str, Any] = {
        "kind": g.kind,
        "size": list(g.size),
        "pos": list(g.pos),
        "quat": list(g.quat),
        "density_factor": g.density_factor,
    }
    if g.vertices is not None:
        d["vertices"] = [list(v) for v in g.vertices]
    return d


def scene_from_dict(d: dict[str, Any]) -> Scene:
    """Parse a scene dict; a malformed one raises SceneError naming what is wrong."""
    if not isinstance(d, dict) or d.get("format") != SCENE_FORMAT:
        raise SceneError(f"not a scene: expected format {SCENE_FORMAT!r}")
    if d.get("version") != SCENE_VERSION:
        raise SceneError(f"unsupported scene version {d.get('version')!r}, not {SCENE_VERSION}")
    try:
        t = d["table"]
        table = Table(
            float(t["top_z"]),
            _pair(t["x_range"]),
            _pair(t["y_range"]),
            float(t["thickness"]),
            float(t["friction"]),
        )
        objects = []
        for o in d["objects"]:
            geoms = tuple(_geom_from_dict(g) for g in o["geoms"])
            obj = ObjectSpec(
                str(o["name"]),
                str(o["class_name"]),
                geoms,
                float(o["mass"]),
                float(o["friction"]),
                _tuple(o["rgba"], 4),
                _tuple(o["rest_quat"], 4),
            )
            objects.append(PlacedObject(obj, _tuple(o["position"], 3), _tuple(o["quaternion"], 4)))
        return Scene(tuple(objects), table, d.get("seed"), str(d.get("kind", "custom")))
    except SimulatorError as exc:
        raise SceneError(f"invalid scene: {exc}") from exc
    except (KeyError, TypeError, ValueError) as exc:
        raise SceneError(f"invalid scene: {type(exc).__name__}: {exc}") from exc


def _pair(v: Any) -> tuple[float, float]:
    a, b = _tuple(v, 2)
    return a, b


def _tuple(v: Any, n: int) -> Any:
    t = tuple(float(x) for x in v)
    if len(t) != n or not all(np.isfinite(t)):
        raise SceneError(f"expected {n} finite numbers, got {v!r}")
    return t


def _geom_from_dict(g: dict[str, Any]) -> GeomSpec:
    verts = g.get("vertices")
    return GeomSpec(
        str(g["kind"]),
        _tuple(g["size"], 3),
        _tuple(g["pos"], 3),
        _tuple(g["quat"], 4),
        float(g.get("density_factor", 1.0)),
        None if verts is None else tuple(_tuple(v, 3) for v in verts),
    )


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write a scene as JSON."""
    Path(path).write_text(json.dumps(scene_to_dict(scene), indent=1))


def load_scene(path: str | Path) -> Scene:
    """Read a scene written by save_scene."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"{path}: cannot read scene: {exc}") from exc
    return scene_from_dict(d)
