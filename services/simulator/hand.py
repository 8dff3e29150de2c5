"""The BarrettHand in MuJoCo: actuators on the URDF's joints; the motor drive with the TorqueSwitch.

The URDF (stair_grasp.common.robot.urdf) brings the links, the joints and three kinds of
<mimic>, which MuJoCo turns into joint equalities: F2's spread follows F1's (one spread motor:
kept), and each distal joint follows its proximal one (removed here: the TorqueSwitch below
replaces it).

TorqueSwitch model (a breakaway, done in the drive, not in the physics): each finger has one
motor whose angle `m` is on the proximal joint's scale. A stiff, force-limited position actuator
pulls the proximal joint toward `m` and another pulls the distal joint toward DISTAL_COUPLING·m
while the finger moves freely. When the proximal link is blocked, the motor runs ahead of it; once
it leads by BREAKAWAY_LAG the clutch breaks away: the proximal target freezes there (the link keeps
pressing with the force that lag gives) and further motor travel goes to the distal joint alone,
which curls on until it too is blocked or reaches its limit. Opening past the breakaway point
re-engages the clutch. The motor position the pucks report (`motor_positions`) is the proximal
angle before breakaway and grows with the distal travel after it, as a real motor encoder does.
A stopped motor keeps its set-point, so a stalled finger keeps squeezing (the BH8's worm drive
holds its load without power).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stair_grasp.common.robot import params
from stair_grasp.simulator import physics
from stair_grasp.simulator.errors import CommandError, ModelError

FINGERS = (1, 2, 3)
PROX_JOINTS = tuple(f"bh_f{f}_prox" for f in FINGERS)
DIST_JOINTS = tuple(f"bh_f{f}_dist" for f in FINGERS)
SPREAD_JOINTS = ("bh_f1_spread", "bh_f2_spread")
PALM_BODY = "bh_palm"
FINGER_BODIES = tuple(f"bh_f{f}_{part}_link" for f in FINGERS for part in ("prox", "dist"))

#: Position-actuator stiffness (N m/rad) and damping (N m s/rad).
PROX_KP, PROX_KV = 50.0, 0.2
DIST_KP, DIST_KV = 30.0, 0.1
SPREAD_KP, SPREAD_KV = 20.0, 0.2
#: Distal links are weaker than proximal ones (the TorqueSwitch's spring, fingertip ~ 6 N).
DIST_EFFORT = 0.5 * params.HAND_FINGER_EFFORT
JOINT_DAMPING = 0.01
JOINT_ARMATURE = 0.001
#: How far (rad) the motor leads a blocked proximal link when the TorqueSwitch breaks away.
BREAKAWAY_LAG = 0.04
#: Distal radians per motor radian after breakaway.
TORQUESWITCH_RATIO = 1.0
#: Friction of the finger and palm surfaces (rubber-coated links).
HAND_FRICTION = 1.0


def add_hand_actuators(spec: mujoco.MjSpec) -> None:
    """Turn the URDF's hand in `spec` into a driven hand: actuators, no distal mimics, contacts."""
    for eq in list(spec.equalities):
        if eq.name1 in DIST_JOINTS:
            spec.delete(eq)
    for name in (*PROX_JOINTS, *DIST_JOINTS, *SPREAD_JOINTS):
        j = spec.joint(name)
        if j is None:
            raise ModelError(f"the hand URDF has no joint {name!r}")
        j.damping = [JOINT_DAMPING, 0.0, 0.0]
        j.armature = JOINT_ARMATURE
    for f, prox, dist in zip(FINGERS, PROX_JOINTS, DIST_JOINTS, strict=True):
        _position_actuator(
            spec, f"bh_f{f}_prox_act", prox, PROX_KP, PROX_KV, params.HAND_FINGER_EFFORT
        )
        _position_actuator(spec, f"bh_f{f}_dist_act", dist, DIST_KP, DIST_KV, DIST_EFFORT)
    _position_actuator(
        spec, "bh_spread_act", SPREAD_JOINTS[0], SPREAD_KP, SPREAD_KV, params.HAND_SPREAD_EFFORT
    )
    for body in FINGER_BODIES:
        spec.add_exclude(bodyname1=PALM_BODY, bodyname2=body)
    for body in (PALM_BODY, *FINGER_BODIES):
        for g in spec.body(body).geoms:
            physics.set_contact(g, HAND_FRICTION)


def _position_actuator(
    spec: mujoco.MjSpec, name: str, joint: str, kp: float, kv: float, effort: float
) -> None:
    a = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    a.set_to_position(kp=kp, kv=kv)
    a.forcelimited = True
    a.forcerange = [-effort, effort]


@dataclass
class _Finger:
    """The TorqueSwitch state of one finger."""

    broken: bool = False
    m_break: float = 0.0  # motor angle at breakaway
    prox_hold: float = 0.0  # proximal target kept after breakaway


class HandDrive:
    """The hand's four motors (F1, F2, F3, spread) driving the actuators of a compiled model.

    Call `update(dt)` once per control period, before stepping the physics.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model, self.data = model, data
        jq = [model.joint(n).qposadr[0] for n in (*PROX_JOINTS, *DIST_JOINTS, SPREAD_JOINTS[0])]
        self._qadr = np.array(jq)
        self._prox_act = np.array([model.actuator(f"bh_f{f}_prox_act").id for f in FINGERS])
        self._dist_act = np.array([model.actuator(f"bh_f{f}_dist_act").id for f in FINGERS])
        self._spread_act = model.actuator("bh_spread_act").id
        self._lo = np.array([*[params.PROXIMAL_RANGE[0]] * 3, params.SPREAD_RANGE[0]])
        self._hi = np.array(
            [
                *[params.PROXIMAL_RANGE[1] + params.DISTAL_RANGE[1] / TORQUESWITCH_RATIO] * 3,
                params.SPREAD_RANGE[1],
            ]
        )
        self.setpoint = np.zeros(4)
        self.target = np.zeros(4)
        self.speed = np.zeros(4)
        self.fingers = [_Finger() for _ in FINGERS]

    def reset(self, proximal: float, spread: float) -> None:
        """Put all three fingers at `proximal` (coupled distal), the spread at `spread`, at rest."""
        q = self.data.qpos
        q[self._qadr[:3]] = proximal
        q[self._qadr[3:6]] = params.DISTAL_COUPLING * proximal
        q[self._qadr[6]] = spread
        q[self.model.joint(SPREAD_JOINTS[1]).qposadr[0]] = spread
        self.setpoint[:] = [proximal, proximal, proximal, spread]
        self.target[:] = self.setpoint
        self.speed[:] = 0.0
        self.fingers = [_Finger() for _ in FINGERS]
        self._write_ctrl()

    def command(self, targets: np.ndarray, velocities: np.ndarray) -> None:
        """Drive motor i toward targets[i] (rad, motor scale) at velocities[i] rad/s; 0 holds."""
        t = np.asarray(targets, dtype=float)
        v = np.asarray(velocities, dtype=float)
        if (
            t.shape != (4,)
            or v.shape != (4,)
            or not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)))
        ):
            raise CommandError("finger targets and velocities must be finite arrays of shape (4,)")
        if np.any(v < 0.0):
            raise CommandError("finger velocities must be >= 0")
        self.target[:] = np.clip(t, self._lo, self._hi)
        self.speed[:] = v

    def stop(self) -> None:
        """Stop every motor; a stalled finger keeps a squeeze of at most BREAKAWAY_LAG.

        The set-point is brought back to within BREAKAWAY_LAG of where the motor really is, as a
        real motor's would: otherwise a later OPEN first unwinds a set-point far past the finger,
        the finger does not move for the stall time, and the puck ends the move at once.
        """
        at = self.motor_positions()
        np.clip(self.setpoint, at - BREAKAWAY_LAG, at + BREAKAWAY_LAG, out=self.setpoint)
        self.target[:] = self.setpoint
        self.speed[:] = 0.0
        self._write_ctrl()

    def motor_positions(self) -> np.ndarray:
        """Motor angles (4,): F1, F2, F3 on the proximal scale (module docstring), spread."""
        q = self.data.qpos[self._qadr]
        out = np.empty(4)
        for i, f in enumerate(self.fingers):
            if f.broken:
                d0 = params.DISTAL_COUPLING * f.m_break
                out[i] = f.m_break + max(0.0, q[3 + i] - d0) / TORQUESWITCH_RATIO
            else:
                out[i] = q[i]
        out[3] = q[6]
        return out

    def update(self, dt: float) -> None:
        """Advance the set-points by one control period and write the actuator controls."""
        step = np.clip(self.target - self.setpoint, -self.speed * dt, self.speed * dt)
        self.setpoint += step
        q = self.data.qpos[self._qadr]
        for i, f in enumerate(self.fingers):
            m = self.setpoint[i]
            if not f.broken and step[i] > 0.0 and m - q[i] > BREAKAWAY_LAG:
                f.broken, f.m_break, f.prox_hold = True, m, m
            elif f.broken and m < f.m_break:
                f.broken = False
        self._write_ctrl()

    def _write_ctrl(self) -> None:
        ctrl = self.data.ctrl
        for i, f in enumerate(self.fingers):
            m = self.setpoint[i]
            if f.broken:
                ctrl[self._prox_act[i]] = f.prox_hold
                d0 = params.DISTAL_COUPLING * f.m_break
                ctrl[self._dist_act[i]] = d0 + (m - f.m_break) * TORQUESWITCH_RATIO
            else:
                ctrl[self._prox_act[i]] = m
                ctrl[self._dist_act[i]] = params.DISTAL_COUPLING * m
        ctrl[self._spread_act] = self.setpoint[3]
