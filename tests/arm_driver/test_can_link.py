"""CanLink over python-can's in-process virtual bus: replies are matched, strays dropped."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator

import can
import pytest

from stair_grasp.arm_driver.can_link import CanLink
from stair_grasp.arm_driver.errors import CanLinkError
from stair_grasp.common import barrett as bt

_channels = itertools.count()


@pytest.fixture
def pair() -> Iterator[tuple[CanLink, can.BusABC]]:
    channel = f"link-test-{next(_channels)}"
    host = can.Bus(interface="virtual", channel=channel)
    pucks = can.Bus(interface="virtual", channel=channel)
    yield CanLink(host), pucks
    host.shutdown()
    pucks.shutdown()


def put(bus: can.BusABC, frame: bt.Frame, **kw: bool) -> None:
    bus.send(
        can.Message(
            arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False, **kw
        )
    )


def test_collect_keeps_the_wanted_replies_and_drops_strays(
    pair: tuple[CanLink, can.BusABC],
) -> None:
    link, pucks = pair
    put(pucks, bt.Frame(bt.SAFETY_BROADCAST_ID, b"\x01\x02"))  # ignored by design
    put(pucks, bt.reply_frame(3, 8, 0))  # a property reply, not a position
    put(pucks, bt.position_frame(9, 1))  # not a WAM puck
    pucks.send(can.Message(arbitration_id=0x1234567, data=b"\x00", is_extended_id=True))
    pucks.send(
        can.Message(is_error_frame=True, arbitration_id=0x423, data=b"\x00", is_extended_id=False)
    )
    for n in (1, 2):
        put(pucks, bt.position_frame(n, 100 * n))
    replies = link.collect(bt.FEEDBACK_POSITION, [1, 2], timeout=0.2)
    assert {n: bt.decode_positions(f.data)[0] for n, f in replies.items()} == {1: 100, 2: 200}
    assert link.dropped == 2 and link.bad == 2


def test_get_property_decodes_and_times_out(pair: tuple[CanLink, can.BusABC]) -> None:
    link, pucks = pair
    put(pucks, bt.reply_frame(5, 0, 200))  # sent before the request: drained as stale
    with pytest.raises(CanLinkError, match="did not answer"):
        link.get_property(5, 0, timeout=0.02)
    request = pucks.recv(timeout=0.1)
    assert request is not None and bytes(request.data) == bt.encode_get(0)
    assert request.arbitration_id == 5


def test_a_bad_reply_is_a_link_error(pair: tuple[CanLink, can.BusABC]) -> None:
    link, pucks = pair

    def answer() -> None:
        msg = pucks.recv(timeout=1.0)
        assert msg is not None
        put(pucks, bt.Frame(bt.feedback_id(4, bt.FEEDBACK_PROPERTY), bytes([0x80, 1, 2, 0])))

    thread = threading.Thread(target=answer)
    thread.start()
    with pytest.raises(CanLinkError, match="bad reply"):
        link.get_property(4, 0, timeout=0.5)
    thread.join()
