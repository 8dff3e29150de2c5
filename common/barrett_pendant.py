"""The safety module's pendant state, the PEN property, as libbarrett decodes it
(SafetyModule::getPendantState): five 3-bit one-hot groups (velocity, torque, voltage, heartbeat,
other: safe / warning / fault), the displayed character, the two lights and the pressed button."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from stair_grasp.common.barrett import FrameError

PENDANT_PARAMETERS = ("velocity", "torque", "voltage", "heartbeat", "other")
PENDANT_LEVELS = ("safe", "warning", "fault")  # one-hot, bits 0, 1, 2 of each 3-bit group


class PendantButton(IntEnum):
    """Bits 27-26 of PEN: the button pressed on the pendant."""

    ESTOP = 0b00
    ACTIVATE = 0b01
    IDLE = 0b10
    NONE = 0b11


@dataclass(frozen=True, slots=True)
class PendantState:
    """What the pendant shows (libbarrett SafetyModule::getPendantState): per-parameter levels."""

    levels: dict[str, str]  # PENDANT_PARAMETERS -> PENDANT_LEVELS
    button: PendantButton = PendantButton.NONE
    activate_light: bool = False
    idle_light: bool = False
    character: int = 0

    def faults(self) -> list[str]:
        """The parameters at fault, e.g. ["velocity"]."""
        return [p for p in PENDANT_PARAMETERS if self.levels.get(p) == "fault"]


def encode_pendant(state: PendantState) -> int:
    """The PEN value of a pendant state; FrameError for an unknown parameter or level."""
    unknown = set(state.levels) - set(PENDANT_PARAMETERS)
    if unknown:
        raise FrameError(f"unknown pendant parameters {sorted(unknown)}")
    if not 0 <= state.character <= 0xFF:
        raise FrameError(f"pendant character {state.character} is not one byte")
    value = 0
    for i, name in enumerate(PENDANT_PARAMETERS):
        level = state.levels.get(name, "safe")
        if level not in PENDANT_LEVELS:
            raise FrameError(f"unknown pendant level {level!r} for {name}")
        value |= (1 << PENDANT_LEVELS.index(level)) << (3 * i)
    value |= state.character << 16
    value |= int(state.idle_light) << 24 | int(state.activate_light) << 25
    return value | int(state.button) << 26


def decode_pendant(value: int) -> PendantState:
    """A PEN value as a PendantState; FrameError when a parameter's 3 bits are not one-hot."""
    levels = {}
    for i, name in enumerate(PENDANT_PARAMETERS):
        bits = (value >> (3 * i)) & 0b111
        if bits not in (1, 2, 4):
            raise FrameError(f"PEN {value:#x}: parameter {name} has bits {bits:03b}, not one-hot")
        levels[name] = PENDANT_LEVELS[bits.bit_length() - 1]
    return PendantState(
        levels=levels,
        button=PendantButton((value >> 26) & 0b11),
        activate_light=bool(value >> 25 & 1),
        idle_light=bool(value >> 24 & 1),
        character=(value >> 16) & 0xFF,
    )
