"""The socketcand server against python-can's own socketcand client, and raw TCP for bad input."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest

from stair_grasp.common import barrett as bt
from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks
from stair_grasp.simulator.socketcand_server import SocketcandServer, format_frame, parse_send


class StillArm:
    """An arm and hand that do not move (JointIO + HandIO)."""

    q = np.array([0.0, -1.0, 0.0, 2.0, 0.0, 0.5, 0.0])

    def joint_positions(self) -> np.ndarray:
        return self.q

    def joint_velocities(self) -> np.ndarray:
        return np.zeros(7)

    def monitored_speed(self) -> float:
        return 0.0

    def set_joint_torques(self, tau: np.ndarray) -> None: ...

    def set_idle(self, braked: bool) -> None: ...

    def finger_positions(self) -> np.ndarray:
        return np.zeros(4)

    def command_fingers(self, targets: np.ndarray, velocities: np.ndarray) -> None: ...

    def stop_fingers(self) -> None: ...


@pytest.fixture
def server() -> Iterator[SocketcandServer]:
    arm = StillArm()
    pucks = VirtualPucks(arm, arm, PuckSettings(start_awake=True, auto_activate_after=None))
    with SocketcandServer(pucks, port=0) as srv:
        yield srv


def connect(srv: SocketcandServer) -> can.BusABC:
    host, port = srv.address
    return can.Bus(interface="socketcand", channel="can0", host=host, port=port, tcp_tune=True)


def recv_all(bus: can.BusABC, n: int, timeout: float = 1.0) -> list[can.Message]:
    out: list[can.Message] = []
    end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            out.append(msg)
    return out


def test_line_codec() -> None:
    assert parse_send("< send 404 1 30 >") == bt.Frame(0x404, b"\x30")
    assert parse_send("< send 001 6 85 0 2 0 0 0 >") == bt.set_frame(1, 5, 2)
    line = format_frame(bt.Frame(0x423, bytes.fromhex("800102")), 1733000000.0)
    assert line == "< frame 423 1733000000.000000 800102 >"
    bad_lines = ("< send 404 2 30 >", "< send 1FFFFFFF 0 >", "< send xyz 1 30 >", "< sned 404 1 >")
    for bad in bad_lines:
        with pytest.raises(bt.FrameError):
            parse_send(bad)


def test_python_can_client_reads_positions_through_the_server(server: SocketcandServer) -> None:
    with connect(server) as bus:
        bus.send(can.Message(arbitration_id=0x404, data=[48], is_extended_id=False))
        replies = recv_all(bus, 7)
    assert sorted(m.arbitration_id for m in replies) == [0x400 | (n << 5) | 3 for n in range(1, 8)]
    assert all(m.dlc == 3 and not m.is_extended_id for m in replies)


def test_two_clients_share_one_bus(server: SocketcandServer) -> None:
    with connect(server) as a, connect(server) as b:
        time.sleep(0.06)  # past the grace period of a freshly opened client
        a.send(can.Message(arbitration_id=0x00A, data=[0], is_extended_id=False))  # GET VERS
        seen_by_b = recv_all(b, 2)
        seen_by_a = recv_all(a, 1)
    assert [m.arbitration_id for m in seen_by_b] == [0x00A, 0x400 | (10 << 5) | 6]
    assert bt.decode_reply(bytes(seen_by_a[0].data), 0) == (0, 197)


def test_malformed_lines_are_skipped_and_the_connection_lives(server: SocketcandServer) -> None:
    with socket.create_connection(server.address, timeout=2.0) as sock:
        assert sock.recv(64) == b"< hi >"
        sock.sendall(b"< open can0 >")
        assert sock.recv(64) == b"< ok >"
        sock.sendall(b"< rawmode >")
        assert sock.recv(64) == b"< ok >"
        sock.sendall(b"garbage > < send 404 9 30 > < send 00A 1 zz >< frobnicate >< send 00A 1 0 >")
        reply = sock.recv(256).decode()
    assert reply.startswith("< frame 546 ") and reply.endswith(" 8000C5000000 >")
    assert server.malformed == 4


def test_group_round_trip_latency_fits_a_500_hz_cycle(server: SocketcandServer) -> None:
    with connect(server) as bus:
        times = []
        for _ in range(50):
            t0 = time.perf_counter()
            bus.send(can.Message(arbitration_id=0x404, data=[48], is_extended_id=False))
            assert len(recv_all(bus, 7)) == 7
            times.append(time.perf_counter() - t0)
    assert float(np.median(times)) < 0.002


def test_a_client_asking_for_another_bus_gets_an_error(server: SocketcandServer) -> None:
    host, port = server.address
    with pytest.raises(can.CanError, match="error"):
        can.Bus(interface="socketcand", channel="vcan7", host=host, port=port)
