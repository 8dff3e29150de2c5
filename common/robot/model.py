"""Pinocchio models of the robot, loaded once from the generated URDF.

- `arm_model(spread, preshape)`: the 7-DOF arm with the hand on it, the hand's joints locked at that
  finger configuration (nq = 7, so q is the WAM's seven joint angles).
- `arm_collision_model(spread, preshape)`: its collision geometry (coal shapes) with the arm's
  self-collision pairs; a fresh copy per call, so a caller may add its scene to it.
- `hand_model()` / `hand_collision_model()`: the hand alone, rooted at the palm frame (nq = 8, in
  the order of `HAND_JOINTS`; every hand joint independent, see `hand_configuration`);
  `hand_boxes(spread, preshape)`: its collision boxes placed in the palm frame.
- `holding_torques(q, hand, mass, depth)` and its inverse `held_mass(q, hand, torques, depth)`:
  the torques that hold arm, hand and a load still; the load the joint torques show, with the
  fingers' links as best explains them (`finger_links`: what a finger's motor reading says of
  its two links).

Cached models are shared: treat them as read-only.
"""

from __future__ import annotations

import itertools
import threading
from functools import lru_cache

import numpy as np
import pinocchio as pin

from stair_grasp.common.robot import params, urdf

BASE_FRAME = "base"
FLANGE_FRAME = "wam_flange"
PALM_FRAME = "bh_palm"
ARM_JOINTS = urdf.ARM_JOINTS
#: The hand's joints in Pinocchio's configuration order (the URDF's tree order).
HAND_JOINTS = (
    "bh_f1_spread",
    "bh_f1_prox",
    "bh_f1_dist",
    "bh_f2_spread",
    "bh_f2_prox",
    "bh_f2_dist",
    "bh_f3_prox",
    "bh_f3_dist",
)
#: Self-collision is checked between bodies at least this many joints apart along the chain:
#: neighbours touch at their shared joint by construction.
SELF_COLLISION_MIN_JOINT_GAP = 2
#: The 8 corners of a box as signs (8, 3) of its half extents, x slowest: corners = signs * half.
BOX_CORNER_SIGNS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
BOX_CORNER_SIGNS.flags.writeable = False


def hand_configuration(spread: float, preshape: float) -> np.ndarray:
    """The hand's 8 joint angles for a spread and a proximal angle, distal links coupled, (8,)."""
    lo, hi = params.SPREAD_RANGE
    if not (lo <= spread <= hi and 0.0 <= preshape <= params.PROXIMAL_RANGE[1]):
        raise ValueError(f"hand configuration out of range: spread={spread}, preshape={preshape}")
    distal = min(params.DISTAL_COUPLING * preshape, params.DISTAL_RANGE[1])
    finger = (preshape, distal)
    return np.array([spread, *finger, spread, *finger, *finger])


def _self_collision_pairs(model: pin.Model, geom: pin.GeometryModel) -> None:
    """Add every pair of geometries whose parent joints are far enough apart along the chain."""
    objects = geom.geometryObjects
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            a, b = objects[i].parentJoint, objects[j].parentJoint
            if abs(int(a) - int(b)) >= SELF_COLLISION_MIN_JOINT_GAP:
                geom.addCollisionPair(pin.CollisionPair(i, j))


@lru_cache(maxsize=64)
def _arm(spread: float, preshape: float) -> tuple[pin.Model, pin.GeometryModel]:
    text = urdf.wam_urdf(with_hand=True)
    full = pin.buildModelFromXML(text)
    full_geom = pin.buildGeomFromUrdfString(full, text, pin.GeometryType.COLLISION)
    q = np.concatenate([np.zeros(params.N_JOINTS), hand_configuration(spread, preshape)])
    locked = [full.getJointId(name) for name in HAND_JOINTS]
    model, geom = pin.buildReducedModel(full, full_geom, locked, q)
    _self_collision_pairs(model, geom)
    return model, geom


def arm_model(spread: float = 0.0, preshape: float = 0.0) -> pin.Model:
    """The arm with the hand locked at (spread, preshape); nq = 7. Shared: do not modify."""
    return _arm(float(spread), float(preshape))[0]


def arm_collision_model(spread: float = 0.0, preshape: float = 0.0) -> pin.GeometryModel:
    """The collision geometry of `arm_model(spread, preshape)`, self-collision pairs set; a copy."""
    return _arm(float(spread), float(preshape))[1].copy()


@lru_cache(maxsize=1)
def _hand() -> tuple[pin.Model, pin.GeometryModel]:
    text = urdf.hand_urdf()
    model = pin.buildModelFromXML(text)
    return model, pin.buildGeomFromUrdfString(model, text, pin.GeometryType.COLLISION)


def hand_model() -> pin.Model:
    """The hand alone, the palm frame its root; nq = 8 in `HAND_JOINTS` order. Shared."""
    return _hand()[0]


def hand_collision_model() -> pin.GeometryModel:
    """The hand's collision boxes (palm, three proximal, three distal links), a copy."""
    return _hand()[1].copy()


def hand_boxes(
    spread: float, preshape: float, distal: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The hand's collision boxes in the palm frame: poses (7, 4, 4) and half extents (7, 3), in
    `hand_collision_model`'s order (palm, then F1, F2, F3 proximal/distal links); the distal
    links coupled to the proximal ones unless `distal` gives their angle."""
    hand, geom = _hand()
    q = hand_configuration(spread, preshape)
    if distal is not None:
        q[[2, 5, 7]] = distal
    data, geom_data = hand.createData(), pin.GeometryData(geom)
    pin.updateGeometryPlacements(hand, data, geom, geom_data, q)
    poses = np.array([m.homogeneous for m in geom_data.oMg])
    return poses, np.array([o.geometry.halfSide for o in geom.geometryObjects])


def _as_q7(q7: np.ndarray) -> np.ndarray:
    q = np.asarray(q7, dtype=float)
    if q.shape != (params.N_JOINTS,) or not np.all(np.isfinite(q)):
        raise ValueError(f"expected 7 finite joint angles, got shape {q.shape}")
    return q


def fk_palm(model: pin.Model, q7: np.ndarray, data: pin.Data | None = None) -> pin.SE3:
    """The palm frame in `base` for the arm's joint angles (any model with frame `bh_palm`)."""
    q = _as_q7(q7)
    data = model.createData() if data is None else data
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(PALM_FRAME)].copy()


_local = threading.local()


def gravity_torques(q7: np.ndarray) -> np.ndarray:
    """Joint torques (N m, (7,)) that hold the arm and the open hand still against gravity."""
    q = _as_q7(q7)
    model = arm_model()
    if getattr(_local, "data", None) is None:
        _local.data = model.createData()
    zero = np.zeros(model.nv)
    return np.array(pin.rnea(model, _local.data, q, zero, zero), dtype=float)


@lru_cache(maxsize=1)
def _arm_and_hand() -> pin.Model:
    """The arm with every hand joint free: nq = 7 + 8, the hand's in `HAND_JOINTS` order."""
    return pin.buildModelFromXML(urdf.wam_urdf(with_hand=True))


def finger_links(motor: np.ndarray, broken: np.ndarray | None = None) -> np.ndarray:
    """Proximal and distal angles (2, 3) of F1, F2, F3 whose motors read `motor` (3,) rad.

    A motor reads on the proximal scale (barrett-wam.md): coupled, the distal link follows the
    proximal one, and travel past the proximal limit curls the distal link on. Once a blocked
    proximal link breaks the TorqueSwitch away, the motor's further travel all goes to the distal
    link, and the reading alone no longer tells the two links' angles apart. `broken[i]` takes
    finger i's clutch as broken away as early as its reading allows: its distal link at the limit
    and its proximal link where the rest of the travel leaves it.
    """
    m = np.asarray(motor, dtype=float).reshape(3)
    hi_prox, hi_dist = params.PROXIMAL_RANGE[1], params.DISTAL_RANGE[1]
    proximal = np.clip(m, 0.0, hi_prox)
    distal = np.minimum(params.DISTAL_COUPLING * proximal + np.maximum(m - hi_prox, 0.0), hi_dist)
    if broken is not None:
        early = np.clip((m - hi_dist) / (1.0 - params.DISTAL_COUPLING), 0.0, hi_prox)
        early_distal = np.clip(m - (1.0 - params.DISTAL_COUPLING) * early, 0.0, hi_dist)
        sel = np.asarray(broken, dtype=bool).reshape(3)
        proximal = np.where(sel, early, proximal)
        distal = np.where(sel, early_distal, distal)
    return np.stack([proximal, distal])


def holding_torques(
    q7: np.ndarray,
    hand: np.ndarray,
    mass: float = 0.0,
    depth: float = 0.0,
    broken: np.ndarray | None = None,
) -> np.ndarray:
    """The joint torques (7,) that hold still against gravity the arm, the hand and `mass` kg
    held `depth` m in front of the palm (along its +z).

    `hand` is ArmState.hand [F1, F2, F3 motor, spread]; its fingers' links as `finger_links`
    places them (coupled, unless `broken` says which TorqueSwitches broke away).
    """
    full = _arm_and_hand()
    if getattr(_local, "full", None) is None:
        _local.full = full.createData()
    data = _local.full
    proximal, distal = finger_links(np.asarray(hand[:3], dtype=float), broken)
    spread = float(np.clip(hand[3], *params.SPREAD_RANGE))
    fingers = [proximal[0], distal[0], spread, proximal[1], distal[1], proximal[2], distal[2]]
    q = np.concatenate([_as_q7(q7), [spread], fingers])
    zero = np.zeros(full.nv)
    torques = np.array(pin.rnea(full, data, q, zero, zero)[: params.N_JOINTS], dtype=float)
    if mass == 0.0:
        return torques
    palm = full.getFrameId(PALM_FRAME)
    pin.computeJointJacobians(full, data, q)
    pin.updateFramePlacements(full, data)
    jac = pin.getFrameJacobian(full, data, palm, pin.LOCAL_WORLD_ALIGNED)[:, : params.N_JOINTS]
    offset = data.oMf[palm].rotation @ np.array([0.0, 0.0, depth])
    at_point = jac[:3] - pin.skew(offset) @ jac[3:]  # the linear Jacobian of that point
    load: np.ndarray = torques - mass * (at_point.T @ full.gravity.linear)
    return load


#: N m per kg below which a pose cannot weigh what the hand holds: the palm near above the
#: shoulder (over the table a kilogram in the hand loads J2 with 6-7 N m)
MIN_WEIGHING_LEVER = 1.0


def held_mass(q7: np.ndarray, hand: np.ndarray, torques: np.ndarray, depth: float) -> float:
    """The mass (kg) `depth` m in front of the palm whose weight explains the joint torques (7,)
    beyond what the arm and the hand need (`holding_torques`): a least-squares fit over the seven
    joints, about 0 for an empty hand. The fingers' links may stand several ways behind their
    motor readings (each TorqueSwitch held or broken away early, `finger_links`), and a finger
    stalled with its distal link curled on moves the hand's own weight by as much as a light
    object would weigh; so the load is fitted for each way and the fit that leaves the least of
    the seven torques unexplained is taken: the links and the load that explain them together.
    NaN in a pose where a weight there barely loads a joint (less than MIN_WEIGHING_LEVER N m
    per kg)."""
    tau = np.asarray(torques, dtype=float)
    coupled = holding_torques(q7, hand)
    per_kg = holding_torques(q7, hand, 1.0, depth) - coupled
    if np.linalg.norm(per_kg) < MIN_WEIGHING_LEVER:
        return float("nan")
    stances = [coupled] + [
        holding_torques(q7, hand, broken=np.array(broken))
        for broken in itertools.product((False, True), repeat=3)
        if any(broken)
    ]
    fits = []
    for own in stances:
        load = tau - own
        mass = float(per_kg @ load / (per_kg @ per_kg))
        fits.append((float(np.linalg.norm(load - mass * per_kg)), mass))
    return min(fits)[1]
