"""The BarrettHand's puck firmware on the virtual bus: moves to a target, stall stop, arrival.

Each of the four hand pucks (F1, F2, F3, spread) starts a move on CMD (HI, OPEN, CLOSE, MOVE),
on SET M, on SET P in PID mode, or on MODE=TRAPEZOIDAL (to E); it ends the move when the motor
arrives, when it made no progress for TSTOP ms (a finger blocked by an object), on CMD TERM or
on MODE=IDLE, and then holds (MODE PID) if HOLD is set. The motors are reached only through
`HandIO` (the MuJoCo world implements it). Times come from the pucks' clock (simulated time).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stair_grasp.common import barrett as bt
from stair_grasp.common.barrett_properties import Prop
from stair_grasp.common.robot import params

_HAND_CT = (195_000, 195_000, 195_000, 36_000)  # close targets, counts
_HAND_MV = (100, 100, 100, 30)  # counts per ms
#: How fast a finger closes (rad/s of its motor) at its default MV.
FINGER_SPEED = _HAND_MV[0] * 1000.0 / params.FINGER_COUNTS_PER_RAD
_ARRIVED_RAD = 0.01
_PROGRESS_RAD = 0.002
SPREAD = 3  # index of the spread motor


class HandIO(Protocol):
    """The BarrettHand's four motors. Called from the CAN server thread: be thread-safe."""

    def finger_positions(self) -> np.ndarray:
        """Shape (4,): proximal angles of F1, F2, F3 and the spread angle, radians."""
        ...

    def command_fingers(self, targets: np.ndarray, velocities: np.ndarray) -> None:
        """Drive each of the 4 motors toward targets[i] (rad) at most velocities[i] (rad/s, > 0).

        A motor with velocity 0 holds where it is. The call replaces every earlier command.
        """
        ...

    def stop_fingers(self) -> None:
        """Stop all four motors where they are (hand idle)."""
        ...


class PuckValues(Protocol):
    """What the hand firmware needs of a puck: its property values and their SET rules."""

    values: dict[Prop, int]

    def write(self, prop: Prop, value: int, now: float) -> None: ...


@dataclass
class FingerMotion:
    """One hand motor's move: `target` (rad) while a move is under way, else None."""

    counts_per_rad: float
    target: float | None = None
    best_error: float = 0.0  # closest the motor came to the target, rad
    progress_at: float = 0.0  # when it last came closer by _PROGRESS_RAD, s


class HandFirmware:
    """The move logic of the four hand pucks, `pucks` in motor order (F1, F2, F3, spread)."""

    def __init__(
        self, hand: HandIO, pucks: Sequence[PuckValues], finger_tstop_ms: int, spread_tstop_ms: int
    ) -> None:
        self.hand, self.pucks = hand, list(pucks)
        self.motions = []
        for i, puck in enumerate(self.pucks):
            spread = i == SPREAD
            cpr = params.SPREAD_COUNTS_PER_RAD if spread else params.FINGER_COUNTS_PER_RAD
            self.motions.append(FingerMotion(cpr))
            puck.values.update({Prop.CTS: params.CTS, Prop.OT: 0, Prop.CT: _HAND_CT[i]})
            puck.values.update(
                {
                    Prop.MV: _HAND_MV[i],
                    Prop.TSTOP: spread_tstop_ms if spread else finger_tstop_ms,
                    Prop.PIDX: i + 1,
                }
            )

    @property
    def moving(self) -> bool:
        return any(m.target is not None for m in self.motions)

    def position_counts(self, index: int, q: np.ndarray) -> int:
        """Encoder counts of motor `index` at motor angles q (4,), rad."""
        return round(float(q[index]) * self.motions[index].counts_per_rad)

    def set(self, index: int, prop: Prop, value: int, now: float) -> None:
        """A host SET to hand puck `index`."""
        puck = self.pucks[index]
        if prop is Prop.CMD:
            targets = {
                bt.HandCommand.HI: 0,
                bt.HandCommand.OPEN: puck.values[Prop.OT],
                bt.HandCommand.CLOSE: puck.values[Prop.CT],
                bt.HandCommand.MOVE: puck.values[Prop.DP],
            }
            if value in targets:
                self._start_move(index, targets[bt.HandCommand(value)], now)
            elif value == bt.HandCommand.TERM:
                self._end_move(index)
            return
        puck.write(prop, value, now)
        if prop is Prop.M or (prop is Prop.P and puck.values[Prop.MODE] == bt.Mode.PID):
            self._start_move(index, value, now)
        elif prop is Prop.MODE and value == bt.Mode.TRAPEZOIDAL:
            self._start_move(index, puck.values[Prop.E], now)
        elif prop is Prop.MODE and value == bt.Mode.IDLE:
            self._end_move(index)

    def advance(self, now: float) -> None:
        """End the moves that arrived or stalled longer than their TSTOP."""
        q = self.hand.finger_positions()
        for i, (puck, m) in enumerate(zip(self.pucks, self.motions, strict=True)):
            if m.target is None:
                continue
            error = abs(m.target - float(q[i]))
            if error < m.best_error - _PROGRESS_RAD:
                m.best_error, m.progress_at = error, now
            stalled = now - m.progress_at > puck.values[Prop.TSTOP] / 1000.0
            if error < _ARRIVED_RAD or stalled:
                self._end_move(i)

    def _start_move(self, index: int, target_counts: int, now: float) -> None:
        m = self.motions[index]
        m.target = target_counts / m.counts_per_rad
        self.pucks[index].values[Prop.MODE] = int(bt.Mode.TRAPEZOIDAL)
        m.best_error = abs(m.target - float(self.hand.finger_positions()[index]))
        m.progress_at = now
        self._command()

    def _end_move(self, index: int) -> None:
        self.motions[index].target = None
        values = self.pucks[index].values
        values[Prop.MODE] = int(bt.Mode.PID if values.get(Prop.HOLD, 0) else bt.Mode.IDLE)
        self._command()

    def _command(self) -> None:
        q = self.hand.finger_positions()
        targets, speeds = np.array(q, dtype=float), np.zeros(4)
        for i, (puck, m) in enumerate(zip(self.pucks, self.motions, strict=True)):
            if m.target is not None:
                targets[i] = m.target
                speeds[i] = puck.values[Prop.MV] * 1000.0 / m.counts_per_rad
        if speeds.any():
            self.hand.command_fingers(targets, speeds)
        else:
            self.hand.stop_fingers()
