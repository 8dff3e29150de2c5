"""Property ids of Barrett pucks, which depend on the puck's kind (ROLE) and firmware (VERS).

Tables from libbarrett's generated property list (src/products/property_list.cpp), as summarised in
shared/reference/barrett-wam.md section 3. Covered: motor pucks (WAM and hand) with VERS >= 175,
the safety module with VERS >= 61, and the old shared table of VERS < 61 (both kinds). Firmware in
between (61..174 on motor pucks) renumbered properties several times and is refused, not guessed.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum
from types import MappingProxyType

from stair_grasp.common.barrett import PropertyError, Role


class Prop(Enum):
    """Property names; the id on the wire comes from `property_id`."""

    VERS = "VERS"
    ROLE = "ROLE"
    SN = "SN"
    ID = "ID"
    ERROR = "ERROR"
    STAT = "STAT"
    ADDR = "ADDR"
    VALUE = "VALUE"
    MODE = "MODE"
    TEMP = "TEMP"
    TENSION = "TENSION"
    GRPA = "GRPA"
    GRPB = "GRPB"
    GRPC = "GRPC"
    CMD = "CMD"
    SAVE = "SAVE"
    LOAD = "LOAD"
    DEF = "DEF"
    T = "T"
    MT = "MT"
    V = "V"
    MV = "MV"
    P = "P"
    DP = "DP"
    E = "E"
    OT = "OT"
    CT = "CT"
    M = "M"
    HOLD = "HOLD"
    TSTOP = "TSTOP"
    KP = "KP"
    KD = "KD"
    KI = "KI"
    ACCEL = "ACCEL"
    IPNM = "IPNM"
    PIDX = "PIDX"
    CTS = "CTS"
    JP = "JP"
    ZERO = "ZERO"
    PEN = "PEN"
    SAFE = "SAFE"
    VL1 = "VL1"
    VL2 = "VL2"
    TL1 = "TL1"
    TL2 = "TL2"
    PWR = "PWR"
    IFAULT = "IFAULT"


P = Prop

#: Ids 0-7 hold on every firmware, the monitor firmware (STAT 0) included.
_COMMON = {P.VERS: 0, P.ROLE: 1, P.SN: 2, P.ID: 3, P.ERROR: 4, P.STAT: 5, P.ADDR: 6, P.VALUE: 7}

#: Firmware VERS >= 61: properties shared by motor pucks and the safety module.
_MAIN_61 = {
    **_COMMON,
    P.MODE: 8, P.TEMP: 9, P.TENSION: 17, P.GRPA: 26, P.GRPB: 27, P.GRPC: 28,
    P.CMD: 29, P.SAVE: 30, P.LOAD: 31, P.DEF: 32,
}  # fmt: skip

MOTOR_175: Mapping[Prop, int] = MappingProxyType(
    {
        **_MAIN_61,
        P.T: 42, P.MT: 43, P.V: 44, P.MV: 45, P.P: 48, P.DP: 50, P.E: 52, P.OT: 54, P.CT: 56,
        P.M: 58, P.CTS: 68, P.PIDX: 70, P.HOLD: 77, P.TSTOP: 78, P.KP: 79, P.KD: 80, P.KI: 81,
        P.ACCEL: 82, P.IPNM: 86, P.JP: 96,
    }
)  # fmt: skip

SAFETY_61: Mapping[Prop, int] = MappingProxyType(
    {
        **_MAIN_61,
        P.ZERO: 42, P.PEN: 43, P.SAFE: 44, P.VL1: 45, P.VL2: 46, P.TL1: 47, P.TL2: 48,
        P.PWR: 53, P.IFAULT: 55,
    }
)  # fmt: skip

#: VERS < 61 (libbarrett's table for VERS 51..60): one list for motor pucks and the safety module.
OLD_60: Mapping[Prop, int] = MappingProxyType(
    {
        **_COMMON,
        P.MODE: 8, P.T: 9, P.V: 10, P.E: 14, P.MT: 16, P.MV: 17, P.P: 26, P.CTS: 30, P.DP: 32,
        P.OT: 34, P.CT: 36, P.TEMP: 39, P.GRPA: 51, P.GRPB: 52, P.GRPC: 53, P.PIDX: 54,
        P.ZERO: 55, P.TSTOP: 64, P.KP: 65, P.KD: 66, P.KI: 67, P.ACCEL: 69, P.TENSION: 70,
        P.PEN: 85, P.SAFE: 86, P.SAVE: 87, P.LOAD: 88, P.DEF: 89, P.VL1: 90, P.VL2: 91,
        P.TL1: 92, P.TL2: 93, P.PWR: 99, P.IFAULT: 100, P.IPNM: 108,
    }
)  # fmt: skip

MONITOR: Mapping[Prop, int] = MappingProxyType(dict(_COMMON))

_MOTOR_ROLES = (Role.MOTOR, Role.WRAPTOR, Role.HAND)


def property_table(role: int, vers: int) -> Mapping[Prop, int]:
    """The property table of a puck with ROLE `role` (options bits allowed) and firmware `vers`."""
    kind = role & 0x1F
    if vers < 61:
        if kind in (*_MOTOR_ROLES, Role.SAFETY):
            return OLD_60
    elif kind == Role.SAFETY:
        return SAFETY_61
    elif kind in _MOTOR_ROLES:
        if vers >= 175:
            return MOTOR_175
        raise PropertyError(f"motor firmware VERS {vers} (61..174) is not supported")
    raise PropertyError(f"no property table for ROLE {role} (kind {kind})")


def property_id(prop: Prop, table: Mapping[Prop, int]) -> int:
    """The id of `prop` in `table`, or a PropertyError naming what is missing."""
    try:
        return table[prop]
    except KeyError:
        raise PropertyError(f"property {prop.value} does not exist on this firmware") from None


def property_name(prop_id: int, table: Mapping[Prop, int]) -> Prop | None:
    """The property with id `prop_id` in `table`, or None when the firmware has none there."""
    return _reverse(table).get(prop_id)


_REVERSED: dict[int, dict[int, Prop]] = {}


def _reverse(table: Mapping[Prop, int]) -> dict[int, Prop]:
    key = id(table)
    if key not in _REVERSED:
        _REVERSED[key] = {v: k for k, v in table.items()}
    return _REVERSED[key]
