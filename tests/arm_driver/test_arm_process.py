"""`python -m stair_grasp.arm_driver` as its own process: settings from the environment, the bus,
CAN to a socketcand server, and a clean exit on SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from arm_fakes import SimBus

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.schemas import ArmState, Health, keys

pytestmark = pytest.mark.integration


def test_the_driver_process_serves_the_arm_and_stops_on_sigterm(
    router: BusConfig, sim_bus: SimBus
) -> None:
    host, port = sim_bus.server.address
    env = {
        **os.environ,
        **router.env(),
        "STAIR_ARM_CAN_HOST": host,
        "STAIR_ARM_CAN_PORT": str(port),
        "STAIR_ARM_WAKE_TIME": "0.05",
        "STAIR_ARM_USE_HAND": "false",
    }
    proc = subprocess.Popen([sys.executable, "-m", "stair_grasp.arm_driver"], env=env)
    try:
        with Bus("api", router) as bus:
            states: list[ArmState] = []
            health: list[Health] = []
            bus.subscribe(keys.ARM_STATE, ArmState, states.append, queue_size=256)
            bus.subscribe(keys.health("arm_driver"), Health, health.append)
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and not (states and states[-1].mode == "hold"):
                time.sleep(0.05)
            assert states and states[-1].mode == "hold", states[-1:] or "no ArmState"
            assert "arm_driver" in bus.alive()
            while time.monotonic() < deadline and not any(h.state == "ok" for h in health):
                time.sleep(0.05)
            assert any(h.state == "ok" for h in health)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
