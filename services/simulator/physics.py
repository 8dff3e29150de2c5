"""MuJoCo model pieces every simulated world shares: physics options, contacts, table, objects.

The settings are the ones that held grasps in tests on this machine (dependencies.md): a 2 ms
step, the implicitfast integrator, elliptic friction cones with impratio 10, condim 4 contacts,
one fixed contact solref for hand, table and objects, and object geoms at priority 1 so that an
object's own friction is the one that counts when it touches the hand or the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stair_grasp.simulator.errors import ModelError
from stair_grasp.simulator.objects import ObjectSpec
from stair_grasp.simulator.shapes import GeomSpec, Quat, Vec3

TIMESTEP = 0.002
IMPRATIO = 10.0
CONDIM = 4
#: Contact time constant and damping ratio (MuJoCo solref), the same for every contact.
SOLREF = (0.01, 1.0)
SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
#: Torsional and rolling friction coefficients added to an object's sliding friction.
TORSIONAL_FRICTION = 0.005
ROLLING_FRICTION = 0.0001

#: Table top height in `base` (the shoulder frame), metres.
TABLE_TOP_Z = -0.10
TABLE_BODY = "table"

_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}


@dataclass(frozen=True)
class Table:
    """A static table: a box whose top face is at `top_z`, spanning x_range by y_range in `base`."""

    top_z: float = TABLE_TOP_Z
    x_range: tuple[float, float] = (0.25, 1.05)
    y_range: tuple[float, float] = (-0.60, 0.60)
    thickness: float = 0.04
    friction: float = 0.5


def wxyz(q: Quat) -> list[float]:
    """MuJoCo's [w, x, y, z] order from the project's [x, y, z, w]."""
    return [q[3], q[0], q[1], q[2]]


def xyzw(q: np.ndarray) -> Quat:
    """The project's [x, y, z, w] order from MuJoCo's [w, x, y, z]."""
    return (float(q[1]), float(q[2]), float(q[3]), float(q[0]))


def new_spec(model_name: str) -> mujoco.MjSpec:
    """An empty MjSpec with the project's physics options (radians, SI units)."""
    spec = mujoco.MjSpec()
    spec.modelname = model_name
    spec.compiler.degree = False
    apply_options(spec)
    return spec


def apply_options(spec: mujoco.MjSpec) -> None:
    """Set the solver options that hold grasps on an existing spec."""
    opt = spec.option
    opt.timestep = TIMESTEP
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = IMPRATIO
    opt.gravity = [0.0, 0.0, -9.81]


def keep_urdf_inertia(spec: mujoco.MjSpec) -> None:
    """Links the URDF gives no <inertial> stay massless, as Pinocchio reads them.

    MuJoCo would otherwise give them the mass of their geoms at water density, and the driver's
    gravity compensation (Pinocchio RNEA on the same URDF) would no longer match the physics.
    Call right after MjSpec.from_string, before adding bodies that take their mass from geoms.
    """
    for body in spec.bodies:
        if body.name != "world" and not body.explicitinertial:
            body.explicitinertial = True
            body.mass = 0.0
            body.inertia = [0.0, 0.0, 0.0]


def set_contact(geom: mujoco.MjsGeom, friction: float, priority: int = 0) -> None:
    """Give a geom the shared contact parameters and a sliding friction coefficient."""
    geom.condim = CONDIM
    geom.solref = list(SOLREF)
    geom.solimp = list(SOLIMP)
    geom.friction = [friction, TORSIONAL_FRICTION, ROLLING_FRICTION]
    geom.priority = priority


def add_table(spec: mujoco.MjSpec, table: Table) -> mujoco.MjsBody:
    """A static table body (one box geom) under the world body."""
    hx = (table.x_range[1] - table.x_range[0]) / 2
    hy = (table.y_range[1] - table.y_range[0]) / 2
    cx = (table.x_range[1] + table.x_range[0]) / 2
    cy = (table.y_range[1] + table.y_range[0]) / 2
    body = spec.worldbody.add_body(name=TABLE_BODY, pos=[cx, cy, table.top_z - table.thickness / 2])
    g = body.add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, table.thickness / 2],
        rgba=[0.55, 0.45, 0.35, 1.0],
    )
    set_contact(g, table.friction)
    return body


def add_object(
    spec: mujoco.MjSpec,
    obj: ObjectSpec,
    position: Vec3,
    quaternion: Quat,
    body_name: str,
    free: bool = True,
) -> mujoco.MjsBody:
    """A body for an object at a pose ([x, y, z, w]); with `free`, it gets a free joint."""
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
        raise ModelError(f"object {obj.name!r} has a non-finite pose")
    body = spec.worldbody.add_body(name=body_name, pos=list(position), quat=wxyz(quaternion))
    if free:
        body.add_freejoint(name=f"{body_name}_free")
    for i, (g, m) in enumerate(zip(obj.geoms, obj.geom_masses(), strict=True)):
        _add_geom(spec, body, g, float(m), obj, f"{body_name}_g{i}")
    return body


def _add_geom(
    spec: mujoco.MjSpec, body: mujoco.MjsBody, g: GeomSpec, mass: float, obj: ObjectSpec, name: str
) -> None:
    geom = body.add_geom(
        name=name,
        type=_GEOM_TYPES[g.kind],
        pos=list(g.pos),
        quat=wxyz(g.quat),
        rgba=list(obj.rgba),
        mass=mass,
    )
    if g.kind == "mesh":
        assert g.vertices is not None
        spec.add_mesh(name=f"{name}_mesh", uservert=np.asarray(g.vertices).ravel().tolist())
        geom.meshname = f"{name}_mesh"
    else:
        geom.size = list(g.size)
    set_contact(geom, obj.friction, priority=1)


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a spec, turning MuJoCo's errors into ModelError."""
    try:
        return spec.compile()
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot compile the model: {exc}") from exc


def free_joint_pose(
    model: mujoco.MjModel, data: mujoco.MjData, body_name: str
) -> tuple[Vec3, Quat]:
    """Position and [x, y, z, w] quaternion of a free body from qpos."""
    jid = model.body(body_name).jntadr[0]
    adr = model.jnt_qposadr[jid]
    q = data.qpos[adr : adr + 7]
    return (float(q[0]), float(q[1]), float(q[2])), xyzw(q[3:7])
