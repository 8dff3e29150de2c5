"""Stopping the driver at any point of its life, and quiet retries while no CAN server is up."""

from __future__ import annotations

import dataclasses
import logging
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from arm_fakes import fake_gravity, running_sim

from stair_grasp.arm_driver import can_link
from stair_grasp.arm_driver.can_link import QUIET_SOCKETCAND, open_bus
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.errors import CanLinkError, StoppedError
from stair_grasp.arm_driver.settings import ArmDriverSettings


@pytest.fixture
def silent_server() -> Iterator[tuple[str, int]]:
    """A TCP listener that accepts connections and never says `< hi >`."""
    with socket.create_server(("127.0.0.1", 0)) as listener:
        accepted: list[socket.socket] = []
        done = threading.Event()

        def accept() -> None:
            listener.settimeout(0.05)
            while not done.is_set():
                try:
                    accepted.append(listener.accept()[0])
                except TimeoutError:
                    continue

        thread = threading.Thread(target=accept, daemon=True)
        thread.start()
        yield listener.getsockname()[:2]
        done.set()
        thread.join()
        for s in accepted:
            s.close()


def test_opening_the_bus_ends_soon_after_stop(silent_server: tuple[str, int]) -> None:
    host, port = silent_server
    settings = ArmDriverSettings(can_host=host, can_port=port)
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    t0 = time.monotonic()
    with pytest.raises(StoppedError):
        open_bus(settings, stop)  # python-can waits for the greeting without a timeout
    assert time.monotonic() - t0 < 0.2 + 3 * can_link.STOP_POLL


def test_a_bus_that_does_not_open_in_time_is_a_link_error(
    silent_server: tuple[str, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    host, port = silent_server
    monkeypatch.setattr(can_link, "OPEN_TIMEOUT", 0.3)
    with pytest.raises(CanLinkError, match="did not open within"):
        open_bus(ArmDriverSettings(can_host=host, can_port=port), threading.Event())


def test_no_server_is_a_link_error_at_once() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening: refused
        t0 = time.monotonic()
        with pytest.raises(CanLinkError, match="no socketcand server"):
            open_bus(ArmDriverSettings(can_port=port), threading.Event())
    assert time.monotonic() - t0 < 1.0


def test_python_cans_retry_warnings_are_rate_limited(caplog: pytest.LogCaptureFixture) -> None:
    logger = logging.getLogger("can.interfaces.socketcand.socketcand")
    before = QUIET_SOCKETCAND.suppressed
    with caplog.at_level(logging.WARNING):
        for _ in range(2000):  # what python-can's busy retry logs in a fraction of a second
            logger.warning("Failed to connect to server: <class 'ConnectionRefusedError'>")
            logger.warning("Got incomplete message => waiting for more data")
        logger.warning("Invalid Frame: < frame 12 >")  # anything else passes
    messages = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("Failed to connect") for m in messages) <= 1
    assert sum(m.startswith("Got incomplete") for m in messages) <= 1
    assert "Invalid Frame: < frame 12 >" in messages
    assert QUIET_SOCKETCAND.suppressed - before >= 3998


def test_bring_up_stops_during_the_pucks_wake_up_and_leaves_the_arm_idle() -> None:
    with running_sim(np.zeros(7)) as sim:  # the pucks boot asleep: the driver wakes them
        settings = dataclasses.replace(sim.settings, wake_time=30.0, use_hand=False)
        driver = ArmDriver(settings, gravity=fake_gravity)
        stop = threading.Event()
        errors: list[Exception] = []

        def connect() -> None:
            try:
                driver.connect(stop)
            except Exception as exc:
                errors.append(exc)

        thread = threading.Thread(target=connect)
        thread.start()
        time.sleep(0.5)
        t0 = time.monotonic()
        stop.set()
        thread.join(timeout=2.0)
        assert not thread.is_alive() and time.monotonic() - t0 < 0.3
        assert len(errors) == 1 and isinstance(errors[0], StoppedError)
        assert "woke" in str(errors[0])
        assert driver.link is None and driver.loop is None
        assert sim.arm.idle
