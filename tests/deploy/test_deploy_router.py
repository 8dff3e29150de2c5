"""router_in_thread: a listening router for the block's length, on a free port or a given one."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy.router import router_in_thread
from stair_grasp.schemas import Heartbeat, keys

pytestmark = pytest.mark.integration


def _listening(config: BusConfig) -> bool:
    host, port = config.endpoint.removeprefix("tcp/").rsplit(":", 1)
    with socket.socket() as s:
        return s.connect_ex((host, int(port))) == 0


def test_buses_meet_through_it_and_it_stops_with_the_block() -> None:
    with router_in_thread() as config:
        assert _listening(config)
        got = threading.Event()
        with Bus("api", config) as a, Bus("perception", config) as b:
            b.subscribe(keys.EXECUTIVE_HEARTBEAT, Heartbeat, lambda _m: got.set())
            deadline = time.monotonic() + 5.0
            while not got.wait(0.05) and time.monotonic() < deadline:
                a.publisher(keys.EXECUTIVE_HEARTBEAT, Heartbeat).put(
                    Heartbeat(stamp=time.time(), seq=0, source="api")
                )
            assert got.is_set()
    assert not _listening(config)
    with router_in_thread(config) as again:  # the port is free again
        assert again is config and _listening(config)


def test_a_port_taken_is_an_error_not_a_hang() -> None:
    with router_in_thread() as config:
        started = time.monotonic()
        taken = pytest.raises(RuntimeError, match=r"did not start: .*in use")
        with taken, router_in_thread(config):
            pass
        assert time.monotonic() - started < 5.0
