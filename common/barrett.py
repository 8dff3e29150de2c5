"""Barrett's CAN protocol as pure functions over bytes: identifiers, property GET/SET, packed data.

No I/O here. Every function that builds a frame validates it and raises a `FrameError` (or a
`PropertyError` for a property the firmware does not have) instead of putting bad bytes on a bus.
Sources: shared/reference/barrett-wam.md sections 1-4 (libbarrett puck.h, motor_puck-inl.h).
Property ids per firmware live in `stair_grasp.common.barrett_properties`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from stair_grasp.common.robot.params import HOST_ID, PUCK_TORQUE_MAX

# --- errors --------------------------------------------------------------------------------------


class BarrettError(Exception):
    """Root of every error of the Barrett protocol codec."""


class FrameError(BarrettError, ValueError):
    """A frame (identifier, length or payload) is malformed or a value does not fit its field."""


class PropertyError(BarrettError, KeyError):
    """A property is unknown to a puck's firmware (role and VERS)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


# --- identifiers ---------------------------------------------------------------------------------

GROUP_FLAG = 0x400
TO_MASK = 0x41F
FROM_MASK = 0x3E0
NODE_MASK = 0x1F
MAX_STANDARD_ID = 0x7FF

#: Host -> pucks broadcast groups (libbarrett puck_group.h).
GROUP_ALL = 0x400
GROUP_TORQUE_LOW = 0x401  # packed torques, pucks 1-4
GROUP_TORQUE_HIGH = 0x402  # packed torques, pucks 5-7
GROUP_WAM = 0x404
GROUP_HAND = 0x405

#: Pucks -> host feedback groups.
FEEDBACK_POSITION = 3
FEEDBACK_PROPERTY = 6
FEEDBACK_SECONDARY = 7

#: The safety module's periodic broadcast, which drivers ignore.
SAFETY_BROADCAST_ID = 0x540

#: socketcand's TCP port: the simulator's CAN server listens there, the driver connects there.
SOCKETCAND_PORT = 29536


def can_id(to: int, from_: int = HOST_ID) -> int:
    """Identifier of a frame from node `from_` to node or group `to`: (to & 0x41F) | (from << 5)."""
    if not 0 <= from_ <= NODE_MASK:
        raise FrameError(f"source node {from_} is outside 0..31")
    if to != (to & TO_MASK):
        raise FrameError(f"destination {to:#x} is neither a node 0..31 nor a group 0x400..0x41f")
    return (to & TO_MASK) | ((from_ & NODE_MASK) << 5)


def feedback_id(puck: int, group: int) -> int:
    """Identifier of a reply from `puck` to feedback group `group`: 0x400 | (puck << 5) | group."""
    if not 0 <= group <= NODE_MASK:
        raise FrameError(f"feedback group {group} is outside 0..31")
    return can_id(GROUP_FLAG | group, puck)


def source_of(arbitration_id: int) -> int:
    """The sending node of a frame."""
    return (_checked_id(arbitration_id) & FROM_MASK) >> 5


def destination_of(arbitration_id: int) -> int:
    """The destination node, or group with the 0x400 flag, of a frame."""
    return _checked_id(arbitration_id) & TO_MASK


def is_group(arbitration_id: int) -> bool:
    """True when the frame goes to a group rather than to one node."""
    return bool(_checked_id(arbitration_id) & GROUP_FLAG)


def _checked_id(arbitration_id: int) -> int:
    if not 0 <= arbitration_id <= MAX_STANDARD_ID:
        raise FrameError(f"identifier {arbitration_id:#x} is not an 11-bit standard identifier")
    return arbitration_id


@dataclass(frozen=True, slots=True)
class Frame:
    """One classic CAN frame with an 11-bit identifier; validated on construction."""

    arbitration_id: int
    data: bytes

    def __post_init__(self) -> None:
        _checked_id(self.arbitration_id)
        if not isinstance(self.data, bytes | bytearray):
            raise FrameError(f"frame data must be bytes, got {type(self.data).__name__}")
        if len(self.data) > 8:
            raise FrameError(f"a classic CAN frame carries at most 8 bytes, got {len(self.data)}")
        object.__setattr__(self, "data", bytes(self.data))

    @property
    def dlc(self) -> int:
        return len(self.data)


# --- enumerations --------------------------------------------------------------------------------


class Status(IntEnum):
    """STAT values: a puck in RESET runs its monitor firmware; SET STAT=READY wakes it."""

    RESET = 0
    ERROR = 1
    READY = 2


class Role(IntEnum):
    """Low five bits of ROLE: the kind of puck."""

    MOTOR = 0
    GIMBALS = 1
    SAFETY = 2
    WRAPTOR = 3
    TRIGGER = 4
    HAND = 5
    FORCE = 6


ROLE_MASK = 0x1F


class Mode(IntEnum):
    """Motor puck MODE values."""

    IDLE = 0
    DUTY = 1
    TORQUE = 2
    PID = 3
    VELOCITY = 4
    TRAPEZOIDAL = 5


class SafetyMode(IntEnum):
    """Safety module MODE values; the host may only move it down."""

    ESTOP = 0
    IDLE = 1
    ACTIVE = 2


class HandCommand(IntEnum):
    """Values of CMD on a hand puck."""

    HOME = 7
    HI = 13
    CLOSE = 18
    MOVE = 19
    OPEN = 20
    TERM = 21


# --- property GET / SET --------------------------------------------------------------------------

SET_FLAG = 0x80
PROPERTY_MASK = 0x7F
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True, slots=True)
class GetRequest:
    prop: int


@dataclass(frozen=True, slots=True)
class SetRequest:
    prop: int
    value: int


def _checked_prop(prop: int) -> int:
    if not 0 <= prop <= PROPERTY_MASK:
        raise FrameError(f"property id {prop} is outside 0..127")
    return prop


def encode_get(prop: int) -> bytes:
    """Payload of a GET request: one byte, the property id with bit 7 clear."""
    return bytes([_checked_prop(prop)])


def encode_set(prop: int, value: int) -> bytes:
    """Payload of a SET: [0x80 | prop, 0, int32 little-endian value], DLC 6 always."""
    _checked_prop(prop)
    if not INT32_MIN <= value <= INT32_MAX:
        raise FrameError(f"value {value} does not fit a 32-bit property")
    return bytes([SET_FLAG | prop, 0]) + int(value).to_bytes(4, "little", signed=True)


def decode_request(data: bytes) -> GetRequest | SetRequest:
    """What a host asks of a puck: a GET (DLC 1) or a SET (DLC 4: 16-bit, DLC 6: 32-bit value)."""
    if len(data) == 1 and not data[0] & SET_FLAG:
        return GetRequest(data[0])
    if len(data) in (4, 6) and data[0] & SET_FLAG:
        return SetRequest(data[0] & PROPERTY_MASK, _le_signed(data[2:]))
    raise FrameError(f"not a property GET or SET: {data.hex()}")


def encode_reply(prop: int, value: int, dlc: int = 6) -> bytes:
    """A puck's answer to a GET: same layout as a SET, DLC 6 (32-bit) or 4 (16-bit value)."""
    if dlc == 6:
        return encode_set(prop, value)
    if dlc == 4:
        _checked_prop(prop)
        if not -(2**15) <= value < 2**15:
            raise FrameError(f"value {value} does not fit a 16-bit reply")
        return bytes([SET_FLAG | prop, 0]) + int(value).to_bytes(2, "little", signed=True)
    raise FrameError(f"a property reply has DLC 4 or 6, not {dlc}")


def decode_reply(data: bytes, prop: int | None = None) -> tuple[int, int]:
    """(property, value) of a GET reply, checked as libbarrett does (DLC 4/6, bit 7, data[1] 0)."""
    if len(data) not in (4, 6):
        raise FrameError(f"a property reply has DLC 4 or 6, got {len(data)}")
    if not data[0] & SET_FLAG:
        raise FrameError(f"a property reply has bit 7 of byte 0 set: {data.hex()}")
    if data[1] != 0:
        raise FrameError(f"a property reply has byte 1 == 0: {data.hex()}")
    got = data[0] & PROPERTY_MASK
    if prop is not None and got != prop:
        raise FrameError(f"expected a reply for property {prop}, got property {got}")
    return got, _le_signed(data[2:])


def _le_signed(raw: bytes) -> int:
    return int.from_bytes(raw, "little", signed=True)


def get_frame(to: int, prop: int, from_: int = HOST_ID) -> Frame:
    return Frame(can_id(to, from_), encode_get(prop))


def set_frame(to: int, prop: int, value: int, from_: int = HOST_ID) -> Frame:
    return Frame(can_id(to, from_), encode_set(prop, value))


def reply_frame(puck: int, prop: int, value: int, dlc: int = 6) -> Frame:
    """A puck's property reply, sent to feedback group 6."""
    return Frame(feedback_id(puck, FEEDBACK_PROPERTY), encode_reply(prop, value, dlc))


# --- packed 22-bit positions ---------------------------------------------------------------------

POSITION_BITS = 22
POSITION_MIN, POSITION_MAX = -(2 ** (POSITION_BITS - 1)), 2 ** (POSITION_BITS - 1) - 1


def encode_position(counts: int) -> bytes:
    """Three bytes of one 22-bit two's-complement value; byte 0 carries 0x80 | bits 21-16."""
    if not POSITION_MIN <= counts <= POSITION_MAX:
        raise FrameError(f"position {counts} does not fit 22 bits")
    raw = counts & 0x3FFFFF
    return bytes([0x80 | (raw >> 16), (raw >> 8) & 0xFF, raw & 0xFF])


def encode_positions(primary: int, secondary: int | None = None) -> bytes:
    """A position reply: DLC 3 (motor encoder) or DLC 6 (motor, then secondary encoder)."""
    out = encode_position(primary)
    return out if secondary is None else out + encode_position(secondary)


def decode_position(data: bytes) -> int:
    """One 22-bit value from 3 bytes; bits 7 and 6 of byte 0 are ignored (both forms accepted)."""
    if len(data) != 3:
        raise FrameError(f"a packed position has 3 bytes, got {len(data)}")
    raw = ((data[0] & 0x3F) << 16) | (data[1] << 8) | data[2]
    return raw - (1 << POSITION_BITS) if raw & (1 << (POSITION_BITS - 1)) else raw


def decode_positions(data: bytes) -> tuple[int, int | None]:
    """(primary, secondary or None) of a DLC 3 or DLC 6 position reply."""
    if len(data) == 3:
        return decode_position(data), None
    if len(data) == 6:
        return decode_position(data[:3]), decode_position(data[3:])
    raise FrameError(f"a position reply has DLC 3 or 6, got {len(data)}")


def position_frame(puck: int, primary: int, secondary: int | None = None) -> Frame:
    """A puck's answer to a group GET P, sent to feedback group 3."""
    return Frame(feedback_id(puck, FEEDBACK_POSITION), encode_positions(primary, secondary))


# --- packed 14-bit torques -----------------------------------------------------------------------

TORQUE_BITS = 14
TORQUE_MIN, TORQUE_MAX = -(2 ** (TORQUE_BITS - 1)), 2 ** (TORQUE_BITS - 1) - 1
TORQUE_PROP_DEFAULT = 42  # T on motor firmware VERS >= 61


def encode_packed_torques(values: Sequence[int], prop: int = TORQUE_PROP_DEFAULT) -> bytes:
    """Eight bytes: 0x80 | prop, then four 14-bit two's-complement values, most significant first.

    Fewer than four values leave the remaining slots zero.
    """
    if len(values) > 4:
        raise FrameError(f"a packed torque frame carries at most 4 values, got {len(values)}")
    v = [0, 0, 0, 0]
    for i, value in enumerate(values):
        if not TORQUE_MIN <= int(value) <= TORQUE_MAX:
            raise FrameError(f"torque {value} does not fit 14 bits")
        v[i] = int(value) & 0x3FFF
    return bytes(
        [
            SET_FLAG | _checked_prop(prop),
            (v[0] >> 6) & 0xFF,
            ((v[0] << 2) & 0xFC) | ((v[1] >> 12) & 0x03),
            (v[1] >> 4) & 0xFF,
            ((v[1] << 4) & 0xF0) | ((v[2] >> 10) & 0x0F),
            (v[2] >> 2) & 0xFF,
            ((v[2] << 6) & 0xC0) | ((v[3] >> 8) & 0x3F),
            v[3] & 0xFF,
        ]
    )


def decode_packed_torques(data: bytes) -> tuple[int, tuple[int, int, int, int]]:
    """(property, four torques) of a packed torque frame."""
    if len(data) != 8:
        raise FrameError(f"a packed torque frame has DLC 8, got {len(data)}")
    if not data[0] & SET_FLAG:
        raise FrameError(f"a packed torque frame has bit 7 of byte 0 set: {data.hex()}")
    b = data
    raw = (
        (b[1] << 6) | (b[2] >> 2),
        ((b[2] & 0x03) << 12) | (b[3] << 4) | (b[4] >> 4),
        ((b[4] & 0x0F) << 10) | (b[5] << 2) | (b[6] >> 6),
        ((b[6] & 0x3F) << 8) | b[7],
    )
    signed = tuple(r - (1 << TORQUE_BITS) if r & (1 << (TORQUE_BITS - 1)) else r for r in raw)
    return b[0] & PROPERTY_MASK, (signed[0], signed[1], signed[2], signed[3])


def saturate_torque(value: float) -> int:
    """Round a puck torque and clip it to ±PUCK_TORQUE_MAX (what the packed frame carries)."""
    return int(max(-PUCK_TORQUE_MAX, min(PUCK_TORQUE_MAX, round(value))))


def wam_torque_frames(puck_torques: Sequence[int], prop: int = TORQUE_PROP_DEFAULT) -> list[Frame]:
    """The two packed torque frames of a 7-DOF WAM: pucks 1-4 to 0x401, pucks 5-7 to 0x402."""
    if len(puck_torques) != 7:
        raise FrameError(f"a 7-DOF WAM takes 7 puck torques, got {len(puck_torques)}")
    return [
        Frame(GROUP_TORQUE_LOW, encode_packed_torques(puck_torques[:4], prop)),
        Frame(GROUP_TORQUE_HIGH, encode_packed_torques(puck_torques[4:], prop)),
    ]
