"""Property tables per puck kind and firmware VERS."""

from __future__ import annotations

import pytest

from stair_grasp.common.barrett import PropertyError, Role
from stair_grasp.common.barrett_properties import Prop, property_id, property_name, property_table


def test_motor_vers_200_matches_the_reference_table() -> None:
    t = property_table(Role.MOTOR, 200)
    expected = {Prop.MODE: 8, Prop.T: 42, Prop.P: 48, Prop.M: 58, Prop.HOLD: 77, Prop.TSTOP: 78,
                Prop.IPNM: 86, Prop.PIDX: 70, Prop.CTS: 68, Prop.JP: 96, Prop.CMD: 29}  # fmt: skip
    assert {k: t[k] for k in expected} == expected
    assert property_table(Role.HAND, 200) is t


def test_safety_module_table() -> None:
    t = property_table(Role.SAFETY, 197)
    got = (t[Prop.ZERO], t[Prop.VL2], t[Prop.TL2], t[Prop.IFAULT], t[Prop.MODE])
    assert got == (42, 46, 48, 55, 8)
    with pytest.raises(PropertyError, match="P does not exist"):
        property_id(Prop.P, t)


def test_old_firmware_moves_p_and_t() -> None:
    t = property_table(Role.MOTOR, 55)
    assert (t[Prop.P], t[Prop.T], t[Prop.MODE]) == (26, 9, 8)
    assert property_name(26, t) is Prop.P


def test_unsupported_firmware_and_roles_are_refused() -> None:
    with pytest.raises(PropertyError):
        property_table(Role.MOTOR, 100)
    with pytest.raises(PropertyError):
        property_table(Role.FORCE, 200)


def test_role_option_bits_are_ignored() -> None:
    assert property_table(Role.HAND | 0x100, 200)[Prop.P] == 48
