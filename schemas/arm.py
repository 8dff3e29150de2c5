"""The arm driver's interface: state, trajectories, hand commands, their status, cancel, e-stop."""

from __future__ import annotations

from dataclasses import field
from typing import Annotated

import numpy as np

from stair_grasp.schemas.codec import Message, register
from stair_grasp.schemas.fields import Array
from stair_grasp.schemas.types import F64, Joints, struct

ARM_MODES = ("disconnected", "idle", "hold", "tracking", "fault", "estop")
HAND_ACTIONS = ("init", "open", "close", "move", "stop")
COMMAND_STATES = ("accepted", "refused", "executing", "succeeded", "aborted", "canceled")


@register
@struct
class ArmState(Message):
    """The WAM and the hand now. `hand` is [F1, F2, F3 proximal, spread] in radians."""

    SCHEMA = "stair.ArmState"
    stamp: float
    seq: int
    positions: Joints
    velocities: Joints
    torques: Joints
    hand: Annotated[F64, Array("<f8", (4,))]
    mode: str
    faults: list[str] = field(default_factory=list)
    active_command: str = ""

    def _check(self) -> None:
        if self.mode not in ARM_MODES:
            raise ValueError(f"unknown mode {self.mode!r}")


@register
@struct
class JointTrajectory(Message):
    """Joint positions (T, 7) to pass through at `times` (T,), seconds from the start."""

    SCHEMA = "stair.JointTrajectory"
    id: str
    times: Annotated[F64, Array("<f8", (None,))]
    positions: Annotated[F64, Array("<f8", (None, 7))]

    def _check(self) -> None:
        if len(self.times) != len(self.positions) or len(self.times) < 2:
            raise ValueError("a trajectory needs matching times and positions, at least 2")
        if self.times[0] != 0.0 or (np.diff(self.times) <= 0).any():
            raise ValueError("times must start at 0 and strictly increase")


@register
@struct
class HandCommand(Message):
    """A BarrettHand command. `move` takes `spread` and/or `fingers` (3 proximal angles, rad)."""

    SCHEMA = "stair.HandCommand"
    id: str
    action: str
    spread: float | None = None
    fingers: Annotated[F64, Array("<f8", (3,))] | None = None

    def _check(self) -> None:
        if self.action not in HAND_ACTIONS:
            raise ValueError(f"unknown hand action {self.action!r}")
        if self.action == "move" and self.spread is None and self.fingers is None:
            raise ValueError("move needs spread or fingers")


@register
@struct
class CommandStatus(Message):
    """What became of a trajectory or hand command; `reason` says why it was refused or aborted."""

    SCHEMA = "stair.CommandStatus"
    id: str
    stamp: float
    state: str
    progress: float = 0.0
    reason: str = ""
    max_error: float = 0.0

    def _check(self) -> None:
        if self.state not in COMMAND_STATES:
            raise ValueError(f"unknown state {self.state!r}")


@register
@struct
class Cancel(Message):
    """Stop the command `id` (or whatever runs, if empty) and hold."""

    SCHEMA = "stair.Cancel"
    id: str = ""
    reason: str = ""


@register
@struct
class EStop(Message):
    """Stop the arm now: hold, then idle. Anyone on the bus may send it."""

    SCHEMA = "stair.EStop"
    stamp: float
    source: str
    reason: str


@register
@struct
class Heartbeat(Message):
    """Sent by whoever commands motion, at >= 10 Hz while the arm moves on its behalf."""

    SCHEMA = "stair.Heartbeat"
    stamp: float
    seq: int
    source: str
