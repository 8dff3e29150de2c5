"""The PEN pendant state, bit for bit as libbarrett decodes it, and round trips."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stair_grasp.common import barrett_pendant as pd


def test_pendant_state_bits_follow_libbarrett() -> None:
    # velocity at fault, torque warning, the rest safe; no button; idle light; character 'I'
    pen = (0b100 << 0) | (0b010 << 3) | (0b001 << 6) | (0b001 << 9) | (0b001 << 12)
    pen |= ord("I") << 16 | 1 << 24 | 0b11 << 26
    state = pd.decode_pendant(pen)
    assert state.levels == {"velocity": "fault", "torque": "warning", "voltage": "safe",
                            "heartbeat": "safe", "other": "safe"}  # fmt: skip
    assert state.faults() == ["velocity"]
    assert state.button is pd.PendantButton.NONE and state.idle_light and not state.activate_light
    assert state.character == ord("I")
    assert pd.encode_pendant(state) == pen
    with pytest.raises(pd.FrameError, match="not one-hot"):
        pd.decode_pendant(0)
    with pytest.raises(pd.FrameError):
        pd.encode_pendant(pd.PendantState(levels={"speed": "fault"}))


@settings(deadline=None)  # a loaded shared machine must not fail a pure test
@given(
    st.lists(st.sampled_from(pd.PENDANT_LEVELS), min_size=5, max_size=5),
    st.sampled_from(list(pd.PendantButton)),
    st.booleans(),
    st.booleans(),
    st.integers(0, 255),
)
def test_pendant_round_trip(
    levels: list[str], button: pd.PendantButton, a: bool, i: bool, c: int
) -> None:
    state = pd.PendantState(dict(zip(pd.PENDANT_PARAMETERS, levels, strict=True)), button, a, i, c)
    assert pd.decode_pendant(pd.encode_pendant(state)) == state
