"""Fixtures shared by the whole suite: free ports and a real Zenoh router (a process or a
thread)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco: headless rendering
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
from helpers import free_port

from stair_grasp.common.bus import BusConfig
from stair_grasp.deploy.router import router_in_thread


def wait_port(port: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.02)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


@pytest.fixture
def bus_config() -> Iterator[BusConfig]:
    """A router in a thread of this process on a free loopback port; yields the BusConfig."""
    with router_in_thread() as config:
        yield config


@pytest.fixture
def router() -> Iterator[BusConfig]:
    """A real router process on a free loopback port; yields the BusConfig to reach it."""
    port = free_port()
    config = BusConfig(robot="test", endpoint=f"tcp/127.0.0.1:{port}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "stair_grasp.deploy.router", "--endpoint", config.endpoint],
        env={**os.environ, **config.env()},
    )
    try:
        wait_port(port)
        yield config
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
