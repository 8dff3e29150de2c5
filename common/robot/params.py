"""The numbers of the robot, in one place.

Sources: shared/reference/barrett-wam.md and conventions.md.

Everything else (the URDF that Pinocchio loads, the MJCF that MuJoCo runs, the driver's
transmission, the planner's IK and collision boxes) is generated from these values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_JOINTS = 7


@dataclass(frozen=True)
class DHRow:
    """One row of the standard (Spong) DH table: T = Rz(theta) Tz(d) Tx(a) Rx(alpha)."""

    a: float
    alpha: float
    d: float


WAM_DH: tuple[DHRow, ...] = (
    DHRow(0.0, -np.pi / 2, 0.0),
    DHRow(0.0, np.pi / 2, 0.0),
    DHRow(0.045, -np.pi / 2, 0.55),
    DHRow(-0.045, np.pi / 2, 0.0),
    DHRow(0.0, -np.pi / 2, 0.30),
    DHRow(0.0, np.pi / 2, 0.0),
    DHRow(0.0, 0.0, 0.0609),
)

#: Height of the J1 axis / shoulder centre above the base link origin (jhu-lcsr/barrett_model).
WAM_BASE_HEIGHT = 0.346

#: Joint limits in radians (WAM Arm User's Manual).
WAM_LOWER = np.array([-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0])
WAM_UPPER = np.array([2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0])

#: Link masses in kg (libbarrett wam7w.conf), links 1..7.
WAM_LINK_MASSES = np.array([10.77, 3.87, 1.80, 2.17, 0.357, 0.409, 0.0755])

#: Software torque limits (N m) and joint PID gains (libbarrett wam7w.conf).
WAM_TORQUE_LIMITS = np.array([25.0, 20.0, 15.0, 15.0, 5.0, 5.0, 5.0])
WAM_KP = np.array([900.0, 2500.0, 600.0, 500.0, 50.0, 50.0, 8.0])
WAM_KD = np.array([10.0, 20.0, 5.0, 2.0, 0.5, 0.5, 0.05])
WAM_KI = np.array([2.5, 5.0, 2.0, 0.5, 0.5, 0.5, 0.1])

#: Trajectory limits (libbarrett defaults are 0.5 rad/s, 0.5 rad/s^2; we allow a little more).
WAM_MAX_VELOCITY = np.array([1.0, 1.0, 1.0, 1.0, 1.5, 1.5, 1.5])
WAM_MAX_ACCELERATION = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0])

#: Home pose (libbarrett zerocal: J4 = 3.13, past the manual's 3.1 limit): folded in its cradle,
#: with J4 at the limit so that every check of the limits accepts it.
WAM_HOME = np.array([0.0, -2.0, 0.0, 3.1, 0.0, 0.0, 0.0])

#: A "ready" pose above the workspace from which grasps start and to which the arm retreats.
WAM_READY = np.array([0.0, -0.6, 0.0, 2.2, 0.0, 0.4, 0.0])

#: Joint-to-motor-position transmission (libbarrett wam7w.conf); rows are motors.
WAM_J2MP = np.array(
    [
        [-42.0, 0, 0, 0, 0, 0, 0],
        [0, 28.25, -16.8155, 0, 0, 0, 0],
        [0, -28.25, -16.8155, 0, 0, 0, 0],
        [0, 0, 0, -18.0, 0, 0, 0],
        [0, 0, 0, 0, 9.7, -9.7, 0],
        [0, 0, 0, 0, 9.7, 9.7, 0],
        [0, 0, 0, 0, 0, 0, -14.93],
    ]
)
WAM_M2JP = np.linalg.inv(WAM_J2MP)

#: Encoder counts per motor revolution.
CTS = 4096

#: Puck torque units per N m of motor torque, per motor.
WAM_IPNM = np.array([2700.0, 2562.0, 2562.0, 2700.0, 4961.0, 4961.0, 4961.0])

#: Saturation of a packed torque value (14-bit two's complement).
PUCK_TORQUE_MAX = 8191

# --- CAN nodes ---------------------------------------------------------------------------------
HOST_ID = 0
WAM_PUCK_IDS = (1, 2, 3, 4, 5, 6, 7)
SAFETY_MODULE_ID = 10
HAND_PUCK_IDS = (11, 12, 13, 14)  # F1, F2, F3, spread

# --- BarrettHand BH8-280 (palm frame of conventions.md) ------------------------------------------
#: Palm collision box: |x| <= PALM_HALF[0], |y| <= PALM_HALF[1], PALM_Z_MIN <= z <= 0.
PALM_HALF_X = 0.045
PALM_HALF_Y = 0.062
PALM_Z_MIN = -0.084
HAND_MASS = 1.2
PALM_MASS = 0.506
PROXIMAL_MASS = 0.141
DISTAL_MASS = 0.041 + 0.062

#: Knuckles sit this far above the palm surface.
KNUCKLE_HEIGHT = 0.012
#: F1/F2 spread axes at (-/+ SPREAD_AXIS_X, 0); each knuckle KNUCKLE_RADIUS from its axis.
SPREAD_AXIS_X = 0.025
KNUCKLE_RADIUS = 0.050
#: F3 (fixed finger) knuckle at (0, +F3_KNUCKLE_Y).
F3_KNUCKLE_Y = 0.050

PROXIMAL_LENGTH = 0.070
PROXIMAL_WIDTH = 0.025  # across the finger (palm-plane direction)
PROXIMAL_THICKNESS = 0.018
DISTAL_LENGTH = 0.050
DISTAL_WIDTH = 0.022
DISTAL_THICKNESS = 0.016
#: The distal link's fixed bend inward at the proximal tip, radians.
DISTAL_BEND = np.deg2rad(42.0)

SPREAD_RANGE = (0.0, np.pi)
PROXIMAL_RANGE = (0.0, np.deg2rad(140.0))
DISTAL_RANGE = (0.0, np.deg2rad(48.0))
#: Coupling: distal angle = DISTAL_COUPLING * proximal angle while the proximal link moves freely.
DISTAL_COUPLING = DISTAL_RANGE[1] / PROXIMAL_RANGE[1]
#: The preshape range of the grasp JSON (proximal angle while approaching).
PRESHAPE_RANGE = (0.0, 2.44)

#: Hand joint effort (N m) and velocity (rad/s) limits for the URDF: estimates (BH8-280 fingers
#: close 140 deg in about 1 s, the spread turns 180 deg in about 1.5 s; ~15 N at the fingertip).
HAND_FINGER_EFFORT = 1.5
HAND_FINGER_VELOCITY = 2.5
HAND_SPREAD_EFFORT = 2.0
HAND_SPREAD_VELOCITY = 2.0

#: Hand puck counts per radian (barrett-wam.md section 6).
FINGER_COUNTS_PER_RAD = CTS / (2 * np.pi) * 125.0
SPREAD_COUNTS_PER_RAD = CTS / (2 * np.pi) * 17.5

#: Flange (J7 frame origin) to palm surface, along the tool z axis (hand base + palm thickness).
FLANGE_TO_PALM = 0.084 + 0.036

#: Approach stand-off: the hand comes in along +z from at least this far back.
APPROACH_DISTANCE = 0.05
#: A pinch's mean speed (m/s) as the palm moves on while the fingers close at their default
#: 1.23 rad/s (MV 100): the arm's descent (motion planner) and the lift tester's are the same.
PINCH_DESCENT_SPEED = 0.06
#: Penetration that counts as a collision for a grasp (conventions.md: ~4 mm).
COLLISION_TOLERANCE = 0.004


def knuckle_positions(spread: float) -> np.ndarray:
    """Knuckle (proximal joint) positions of F1, F2, F3 in the palm frame, shape (3, 3)."""
    s = float(spread)
    return np.array(
        [
            [
                -SPREAD_AXIS_X - KNUCKLE_RADIUS * np.sin(s),
                -KNUCKLE_RADIUS * np.cos(s),
                KNUCKLE_HEIGHT,
            ],
            [
                SPREAD_AXIS_X + KNUCKLE_RADIUS * np.sin(s),
                -KNUCKLE_RADIUS * np.cos(s),
                KNUCKLE_HEIGHT,
            ],
            [0.0, F3_KNUCKLE_Y, KNUCKLE_HEIGHT],
        ]
    )


def finger_directions(spread: float) -> np.ndarray:
    """Unit vectors in the palm plane along which each flat (0 rad) finger points outward, (3, 3).

    F1 and F2 turn with the spread about their axes; at spread 0 both point along -y, F3 along +y.
    The fingers close toward the palm centre, so each finger's closing direction is -direction.
    """
    s = float(spread)
    return np.array(
        [
            [-np.sin(s), -np.cos(s), 0.0],
            [np.sin(s), -np.cos(s), 0.0],
            [0.0, 1.0, 0.0],
        ]
    )
