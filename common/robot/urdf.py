"""The URDF of the WAM 7-DOF and the BarrettHand BH8-280, generated from `params`.

One generator serves every consumer: Pinocchio (planner FK, RNEA for the driver), coal (through
`pin.buildGeomFromUrdfString`) and MuJoCo (the simulator turns it into MJCF with `mujoco.MjSpec`).

Frames:
- `base` (the root) is DH frame 0 at the shoulder, where the J1 and J2 axes meet, z up. `base_link`
  hangs below it; its origin is the mounting plate, WAM_BASE_HEIGHT below `base`.
- Standard (Spong) DH: T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i). URDF turns a joint after its
  fixed origin, so link `wam_link{i}` is DH frame i-1 turned by theta_i about its z (the joint
  axis); joint i+1 then sits at Tz(d_i) Tx(a_i) Rx(alpha_i) from it. `wam_flange` is DH frame 7.
- With the hand: `bh_base_link` at the flange (same axes), then `bh_palm`, the palm frame of
  conventions.md (origin the centre of the palm surface, +z approach, +y toward F3), FLANGE_TO_PALM
  along the flange's z.

Hand joints (all revolute):
- `bh_f1_spread`, `bh_f2_spread`: F1 and F2 turn oppositely about spread axes at
  (-/+SPREAD_AXIS_X, 0); F2 mimics F1 (one spread motor drives both).
- `bh_f{1,2,3}_prox`: 0 = flat in the palm plane pointing outward, pi/2 = along +z, up to 140 deg.
- `bh_f{1,2,3}_dist`: 0..48 deg on top of the distal link's fixed 42 deg bend. The <mimic> tag
  (multiplier DISTAL_COUPLING) is the coupling while the proximal link moves freely; the
  TorqueSwitch breaks it once the proximal link is blocked, so a simulator that models the
  breakaway replaces it.
Pinocchio's parser ignores <mimic> by default: there all eight hand joints are independent
(configuration order F1 spread, F1 prox, F1 dist, F2 ..., F3 prox, F3 dist). MuJoCo turns each
<mimic> into a joint equality.

Collision geometry is boxes and cylinders only (urdfdom has no capsule), slightly larger than the
real links; visual geometry is the same. The hand's boxes are exactly those of conventions.md.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from stair_grasp.common.robot import params

ARM_JOINTS = tuple(f"wam_j{i}" for i in range(1, params.N_JOINTS + 1))
ARM_LINKS = tuple(f"wam_link{i}" for i in range(1, params.N_JOINTS + 1))
FINGERS = (1, 2, 3)

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class _Shape:
    """A collision/visual primitive: 'box' (size = full extents) or 'cylinder' (radius, length)."""

    kind: str
    size: tuple[float, ...]
    xyz: Vec3 = _ZERO
    rpy: Vec3 = _ZERO

    def inertia(self, mass: float) -> tuple[float, float, float]:
        """Principal moments of a solid body of this shape about its centre, in its own axes."""
        if self.kind == "box":
            x, y, z = self.size
            return (
                mass * (y * y + z * z) / 12,
                mass * (x * x + z * z) / 12,
                mass * (x * x + y * y) / 12,
            )
        r, h = self.size
        side = mass * (3 * r * r + h * h) / 12
        return side, side, mass * r * r / 2


def _box(size: Vec3, xyz: Vec3 = _ZERO, rpy: Vec3 = _ZERO) -> _Shape:
    return _Shape("box", size, xyz, rpy)


def _cyl(radius: float, length: float, xyz: Vec3 = _ZERO, rpy: Vec3 = _ZERO) -> _Shape:
    return _Shape("cylinder", (radius, length), xyz, rpy)


_ALONG_Y = (np.pi / 2, 0.0, 0.0)  # rpy turning a cylinder's z axis onto -y

# Arm geometry in each link's frame (see the module docstring for where the frames are). The
# first shape of a link also carries its mass. Sizes are near the real housings', trimmed so that
# the folded home pose (WAM_HOME) is free of self-collision and bodies two joints apart never
# touch within the joint limits (tests/common/test_robot_urdf.py checks both).
_A = params.WAM_DH[2].a  # 0.045 elbow offset
_UPPER = params.WAM_DH[2].d  # 0.55 shoulder to elbow
_FORE = params.WAM_DH[4].d  # 0.30 elbow to wrist
_BASE_LINK_SHAPES = (_box((0.22, 0.22, 0.20), xyz=(0.0, 0.0, 0.10)),)
_ARM_SHAPES: tuple[tuple[_Shape, ...], ...] = (
    # link 1: the J1 housing between the base and the shoulder, turning about vertical z.
    (_cyl(0.10, 0.07, xyz=(0.0, 0.0, -0.135)),),
    # link 2: the shoulder pitch housing around the shoulder centre (its z is the J2 axis).
    (_cyl(0.08, 0.18),),
    # link 3: the upper arm, along z from the shoulder to the elbow.
    (
        _cyl(0.045, 0.42, xyz=(0.0, 0.0, 0.30)),
        _cyl(0.055, 0.14, xyz=(_A, 0.0, _UPPER), rpy=_ALONG_Y),
    ),
    # link 4: the elbow housing (about the J4 axis, z) and the forearm tube along -y.
    (
        _cyl(0.04, 0.24, xyz=(-_A, -0.12, 0.0), rpy=_ALONG_Y),
        _cyl(0.06, 0.12),
    ),
    # link 5: the wrist's first housing, at the end of the forearm (its z is the forearm axis).
    (_cyl(0.04, 0.06, xyz=(0.0, 0.0, _FORE - 0.08)),),
    # link 6: the wrist pitch housing around the wrist centre (its z is the J6 axis).
    (_cyl(0.045, 0.11),),
    # link 7: the J7 rotor from the wrist centre to the flange.
    (_cyl(0.04, params.WAM_DH[6].d, xyz=(0.0, 0.0, params.WAM_DH[6].d / 2)),),
)

# The hand's adapter between the flange and the bottom of the palm box (in `bh_base_link`).
_HAND_BASE_LENGTH = params.FLANGE_TO_PALM + params.PALM_Z_MIN
_HAND_BASE_SHAPES = (_cyl(0.04, _HAND_BASE_LENGTH, xyz=(0.0, 0.0, _HAND_BASE_LENGTH / 2)),)
_PALM_SHAPES = (
    _box(
        (2 * params.PALM_HALF_X, 2 * params.PALM_HALF_Y, -params.PALM_Z_MIN),
        xyz=(0.0, 0.0, params.PALM_Z_MIN / 2),
    ),
)
_PROX_SHAPES = (
    _box(
        (params.PROXIMAL_LENGTH, params.PROXIMAL_WIDTH, params.PROXIMAL_THICKNESS),
        xyz=(params.PROXIMAL_LENGTH / 2, 0.0, 0.0),
    ),
)
_DIST_SHAPES = (
    _box(
        (params.DISTAL_LENGTH, params.DISTAL_WIDTH, params.DISTAL_THICKNESS),
        xyz=(params.DISTAL_LENGTH / 2, 0.0, 0.0),
    ),
)
#: The knuckle housing that turns with the spread: a token mass, no geometry of its own.
_KNUCKLE_MASS = 0.005
_KNUCKLE_SHAPE = _box((0.02, 0.02, 0.02))

#: Finger joints curl about -y of the finger's frame (its x points along the finger).
_CURL_AXIS = (0.0, -1.0, 0.0)


def _num(value: float) -> str:
    return repr(float(value))  # the shortest text that reads back as the same double


def _fmt(values: Iterable[float]) -> str:
    return " ".join(_num(v) for v in values)


class _Builder:
    """Accumulates links and joints into one <robot> element."""

    def __init__(self, name: str) -> None:
        self.robot = ET.Element("robot", name=name)
        # MuJoCo reads this extension (urdfdom ignores it): keep every link as a named body.
        mujoco = ET.SubElement(self.robot, "mujoco")
        ET.SubElement(mujoco, "compiler", fusestatic="false", discardvisual="true")

    def link(self, name: str, mass: float = 0.0, shapes: tuple[_Shape, ...] = ()) -> None:
        el = ET.SubElement(self.robot, "link", name=name)
        if mass > 0.0:
            body = shapes[0] if shapes else _KNUCKLE_SHAPE
            ixx, iyy, izz = body.inertia(mass)
            inertial = ET.SubElement(el, "inertial")
            ET.SubElement(inertial, "origin", xyz=_fmt(body.xyz), rpy=_fmt(body.rpy))
            ET.SubElement(inertial, "mass", value=_num(mass))
            ET.SubElement(
                inertial,
                "inertia",
                ixx=_num(ixx),
                iyy=_num(iyy),
                izz=_num(izz),
                ixy="0",
                ixz="0",
                iyz="0",
            )
        for i, shape in enumerate(shapes):
            for tag in ("visual", "collision"):
                geom_el = ET.SubElement(el, tag, name=f"{name}_{tag}_{i}")
                ET.SubElement(geom_el, "origin", xyz=_fmt(shape.xyz), rpy=_fmt(shape.rpy))
                geometry = ET.SubElement(geom_el, "geometry")
                if shape.kind == "box":
                    ET.SubElement(geometry, "box", size=_fmt(shape.size))
                else:
                    r, h = shape.size
                    ET.SubElement(geometry, "cylinder", radius=_num(r), length=_num(h))

    def joint(
        self,
        name: str,
        parent: str,
        child: str,
        xyz: Vec3 = _ZERO,
        rpy: Vec3 = _ZERO,
        *,
        axis: Vec3 = (0.0, 0.0, 1.0),
        limits: tuple[float, float, float, float] | None = None,
        mimic: tuple[str, float] | None = None,
    ) -> None:
        """A fixed joint, or a revolute one when `limits` = (lower, upper, effort, velocity)."""
        kind = "fixed" if limits is None else "revolute"
        el = ET.SubElement(self.robot, "joint", name=name, type=kind)
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=child)
        ET.SubElement(el, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))
        if limits is not None:
            lower, upper, effort, velocity = limits
            ET.SubElement(el, "axis", xyz=_fmt(axis))
            ET.SubElement(
                el,
                "limit",
                lower=_num(lower),
                upper=_num(upper),
                effort=_num(effort),
                velocity=_num(velocity),
            )
        if mimic is not None:
            ET.SubElement(el, "mimic", joint=mimic[0], multiplier=_num(mimic[1]), offset="0")

    def xml(self) -> str:
        ET.indent(self.robot)
        return ET.tostring(self.robot, encoding="unicode", xml_declaration=True)


def _add_arm(b: _Builder) -> None:
    b.link("base")
    b.link("base_link", shapes=_BASE_LINK_SHAPES)
    b.joint("base_link_joint", "base", "base_link", xyz=(0.0, 0.0, -params.WAM_BASE_HEIGHT))
    parent, origin = "base", ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for i, (row, shapes) in enumerate(zip(params.WAM_DH, _ARM_SHAPES, strict=True)):
        child = ARM_LINKS[i]
        b.link(child, float(params.WAM_LINK_MASSES[i]), shapes)
        limits = (
            float(params.WAM_LOWER[i]),
            float(params.WAM_UPPER[i]),
            float(params.WAM_TORQUE_LIMITS[i]),
            float(params.WAM_MAX_VELOCITY[i]),
        )
        b.joint(ARM_JOINTS[i], parent, child, *origin, limits=limits)
        parent, origin = child, ((row.a, 0.0, row.d), (row.alpha, 0.0, 0.0))
    b.link("wam_flange")
    b.joint("wam_flange_joint", parent, "wam_flange", *origin)


def _add_hand(b: _Builder, parent: str | None) -> None:
    """The hand below `parent` (the flange), or as its own root `bh_palm` when parent is None."""
    if parent is not None:
        b.link("bh_base_link", 0.0, _HAND_BASE_SHAPES)
        b.joint("bh_base_joint", parent, "bh_base_link")
        b.joint("bh_palm_joint", "bh_base_link", "bh_palm", xyz=(0.0, 0.0, params.FLANGE_TO_PALM))
    b.link("bh_palm", params.PALM_MASS, _PALM_SHAPES)
    h = params.KNUCKLE_HEIGHT
    finger_limits = (*params.PROXIMAL_RANGE, params.HAND_FINGER_EFFORT, params.HAND_FINGER_VELOCITY)
    dist_limits = (*params.DISTAL_RANGE, params.HAND_FINGER_EFFORT, params.HAND_FINGER_VELOCITY)
    spread_limits = (*params.SPREAD_RANGE, params.HAND_SPREAD_EFFORT, params.HAND_SPREAD_VELOCITY)
    for f in FINGERS:
        if f == 3:
            knuckle_parent, knuckle_xyz, yaw = "bh_palm", (0.0, params.F3_KNUCKLE_Y, h), np.pi / 2
        else:
            side = -1.0 if f == 1 else 1.0
            knuckle_parent = f"bh_f{f}_spread_link"
            b.link(knuckle_parent, _KNUCKLE_MASS)
            b.joint(
                f"bh_f{f}_spread",
                "bh_palm",
                knuckle_parent,
                xyz=(side * params.SPREAD_AXIS_X, 0.0, h),
                axis=(0.0, 0.0, side),
                limits=spread_limits,
                mimic=("bh_f1_spread", 1.0) if f == 2 else None,
            )
            knuckle_xyz, yaw = (0.0, -params.KNUCKLE_RADIUS, 0.0), -np.pi / 2
        prox, dist = f"bh_f{f}_prox_link", f"bh_f{f}_dist_link"
        b.link(prox, params.PROXIMAL_MASS, _PROX_SHAPES)
        b.joint(
            f"bh_f{f}_prox",
            knuckle_parent,
            prox,
            xyz=knuckle_xyz,
            rpy=(0.0, 0.0, yaw),
            axis=_CURL_AXIS,
            limits=finger_limits,
        )
        b.link(dist, params.DISTAL_MASS, _DIST_SHAPES)
        b.joint(
            f"bh_f{f}_dist",
            prox,
            dist,
            xyz=(params.PROXIMAL_LENGTH, 0.0, 0.0),
            rpy=(0.0, -params.DISTAL_BEND, 0.0),
            axis=_CURL_AXIS,
            limits=dist_limits,
            mimic=(f"bh_f{f}_prox", params.DISTAL_COUPLING),
        )


def wam_urdf(with_hand: bool = True) -> str:
    """The WAM (and, by default, the BarrettHand on its flange) as a URDF string."""
    b = _Builder("wam7_bh8" if with_hand else "wam7")
    _add_arm(b)
    if with_hand:
        _add_hand(b, "wam_flange")
    return b.xml()


def hand_urdf() -> str:
    """The BarrettHand alone, its root link `bh_palm` being the palm frame, as a URDF string."""
    b = _Builder("bh8")
    _add_hand(b, None)
    return b.xml()
