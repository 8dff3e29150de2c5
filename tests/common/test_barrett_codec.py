"""Byte-for-byte checks of the Barrett frame codec against barrett-wam.md, plus round-trips."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stair_grasp.common import barrett as bt


def test_identifiers_follow_the_bit_layout() -> None:
    assert bt.can_id(1) == 0x001  # host (node 0) -> puck 1
    assert bt.can_id(bt.GROUP_WAM) == 0x404
    assert bt.can_id(0x405, 0) == 0x405
    assert bt.feedback_id(1, bt.FEEDBACK_POSITION) == 0x423  # the "< frame 423 ... >" example
    assert bt.feedback_id(7, bt.FEEDBACK_PROPERTY) == 0x400 | (7 << 5) | 6 == 0x4E6
    assert bt.can_id(10, 0) == 0x00A
    assert bt.source_of(0x423) == 1 and bt.destination_of(0x423) == 0x403
    assert bt.is_group(0x423) and not bt.is_group(0x00B)


@pytest.mark.parametrize(("to", "from_"), [(0x20, 0), (0x800, 0), (1, 32), (1, -1)])
def test_bad_identifiers_raise_frame_error(to: int, from_: int) -> None:
    with pytest.raises(bt.FrameError):
        bt.can_id(to, from_)


def test_get_and_set_payloads() -> None:
    assert bt.encode_get(48) == bytes([0x30])  # "< send 404 1 30 >": GET P to the WAM group
    assert bt.get_frame(bt.GROUP_WAM, 48) == bt.Frame(0x404, b"\x30")
    assert bt.encode_set(5, 2) == bytes([0x85, 0x00, 0x02, 0x00, 0x00, 0x00])  # SET STAT=2
    assert bt.encode_set(8, -1) == bytes([0x88, 0, 0xFF, 0xFF, 0xFF, 0xFF])
    assert bt.set_frame(11, 29, 13).data == bytes([0x9D, 0, 13, 0, 0, 0])  # hand HI


def test_decode_request_and_reply() -> None:
    assert bt.decode_request(b"\x30") == bt.GetRequest(48)
    assert bt.decode_request(bytes([0x85, 0, 2, 0, 0, 0])) == bt.SetRequest(5, 2)
    assert bt.decode_request(bytes([0x88, 0, 0xFE, 0xFF])) == bt.SetRequest(8, -2)  # DLC 4
    assert bt.decode_reply(bytes([0x80, 0, 200, 0, 0, 0]), prop=0) == (0, 200)
    assert bt.decode_reply(bytes([0x85, 0, 0xFF, 0xFF])) == (5, -1)


@pytest.mark.parametrize(
    "data",
    [b"", b"\x85", bytes([0x05, 0, 2, 0, 0, 0]), bytes([0x85, 1, 2, 0, 0, 0]), b"\x85\x00\x02"],
)
def test_malformed_replies_are_refused(data: bytes) -> None:
    with pytest.raises(bt.FrameError):
        bt.decode_reply(data)


def test_reply_for_the_wrong_property_is_refused() -> None:
    with pytest.raises(bt.FrameError, match="expected a reply for property 5"):
        bt.decode_reply(bytes([0x80, 0, 1, 0, 0, 0]), prop=5)


def test_packed_positions_example_and_sign() -> None:
    assert bt.position_frame(1, 0x102) == bt.Frame(0x423, bytes.fromhex("800102"))
    assert bt.decode_positions(bytes.fromhex("800102")) == (258, None)
    assert bt.decode_positions(bytes.fromhex("000102")) == (258, None)  # bit 7 clear accepted
    assert bt.encode_position(-1) == bytes([0xBF, 0xFF, 0xFF])
    assert bt.decode_position(bytes([0xBF, 0xFF, 0xFF])) == -1
    assert bt.decode_position(bytes([0x3F, 0xFF, 0xFF])) == -1
    assert bt.decode_position(bytes([0xA0, 0, 0])) == bt.POSITION_MIN
    assert bt.decode_positions(bt.encode_positions(5, -7)) == (5, -7)
    with pytest.raises(bt.FrameError):
        bt.encode_position(bt.POSITION_MAX + 1)
    with pytest.raises(bt.FrameError):
        bt.decode_positions(b"\x80\x00\x00\x00")


def test_packed_torques_follow_the_bit_recipe() -> None:
    v = (1, -1, 8191, -8192)
    data = bt.encode_packed_torques(v)
    b1 = (1 >> 6) & 0xFF
    b2 = ((1 << 2) & 0xFC) | ((0x3FFF >> 12) & 3)
    b3 = (0x3FFF >> 4) & 0xFF
    b4 = ((0x3FFF << 4) & 0xF0) | ((8191 >> 10) & 0xF)
    b5 = (8191 >> 2) & 0xFF
    b6 = ((8191 << 6) & 0xC0) | ((0x2000 >> 8) & 0x3F)
    b7 = 0x2000 & 0xFF
    assert data == bytes([0x80 | 42, b1, b2, b3, b4, b5, b6, b7])
    assert bt.decode_packed_torques(data) == (42, v)
    frames = bt.wam_torque_frames([1, 2, 3, 4, 5, 6, 7])
    assert [f.arbitration_id for f in frames] == [0x401, 0x402]
    assert bt.decode_packed_torques(frames[1].data) == (42, (5, 6, 7, 0))
    with pytest.raises(bt.FrameError):
        bt.encode_packed_torques([8192])
    with pytest.raises(bt.FrameError):
        bt.wam_torque_frames([0] * 6)


def test_saturate_torque_clips_symmetrically() -> None:
    assert bt.saturate_torque(1e9) == 8191
    assert bt.saturate_torque(-1e9) == -8191
    assert bt.saturate_torque(12.6) == 13


def test_frame_validates_itself() -> None:
    with pytest.raises(bt.FrameError):
        bt.Frame(0x800, b"")
    with pytest.raises(bt.FrameError):
        bt.Frame(1, bytes(9))


@settings(deadline=None)  # a loaded shared machine must not fail a pure test
@given(st.integers(bt.POSITION_MIN, bt.POSITION_MAX), st.integers(bt.POSITION_MIN, bt.POSITION_MAX))
def test_positions_round_trip(a: int, b: int) -> None:
    assert bt.decode_positions(bt.encode_positions(a)) == (a, None)
    assert bt.decode_positions(bt.encode_positions(a, b)) == (a, b)


@settings(deadline=None)  # a loaded shared machine must not fail a pure test
@given(st.lists(st.integers(bt.TORQUE_MIN, bt.TORQUE_MAX), min_size=4, max_size=4))
def test_torques_round_trip(values: list[int]) -> None:
    assert bt.decode_packed_torques(bt.encode_packed_torques(values))[1] == tuple(values)


@settings(deadline=None)  # a loaded shared machine must not fail a pure test
@given(st.integers(0, 127), st.integers(bt.INT32_MIN, bt.INT32_MAX))
def test_set_and_reply_round_trip(prop: int, value: int) -> None:
    assert bt.decode_request(bt.encode_set(prop, value)) == bt.SetRequest(prop, value)
    assert bt.decode_reply(bt.encode_reply(prop, value)) == (prop, value)


@settings(deadline=None)  # a loaded shared machine must not fail a pure test
@given(st.integers(0, 31), st.integers(0, 31))
def test_feedback_ids_round_trip(puck: int, group: int) -> None:
    fid = bt.feedback_id(puck, group)
    assert bt.source_of(fid) == puck and bt.destination_of(fid) == 0x400 | group
