"""`python -m stair_grasp.arm_driver` as its own process: settings from the environment, the bus,
CAN to a socketcand server, and a clean exit on SIGTERM."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from arm_fakes import SimBus
from helpers import free_port

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.schemas import ArmState, Health, keys

pytestmark = pytest.mark.integration


def driver_env(router: BusConfig, sim_bus: SimBus, wake_time: str) -> dict[str, str]:
    """The driver's environment: the test's router, the simulated bus, the pucks' wake time."""
    host, port = sim_bus.server.address
    return {
        **router.env(),
        "STAIR_ARM_CAN_HOST": host,
        "STAIR_ARM_CAN_PORT": str(port),
        "STAIR_ARM_WAKE_TIME": wake_time,
    }


def test_the_driver_process_serves_the_arm_and_stops_on_sigterm(
    router: BusConfig, sim_bus: SimBus
) -> None:
    env = {**os.environ, **driver_env(router, sim_bus, "0.05"), "STAIR_ARM_USE_HAND": "false"}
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


class DriverProcess:
    """`python -m stair_grasp.arm_driver` with its log lines collected as they come."""

    def __init__(self, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "stair_grasp.arm_driver"],
            env={**os.environ, **env},
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        assert self.proc.stdout is not None
        self._reader = threading.Thread(
            target=lambda out: self.lines.extend(out), args=(self.proc.stdout,), daemon=True
        )
        self._reader.start()

    def wait_for(self, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            time.sleep(0.02)
        return False

    def stop(self, sig: signal.Signals) -> float:
        """Send `sig`; how long the process took to exit (it must exit with 0)."""
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        assert self.proc.wait(timeout=10) == 0
        self._reader.join(timeout=2)
        return time.monotonic() - t0

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def test_without_a_can_server_the_driver_retries_quietly_and_stops_at_once(
    router: BusConfig,
) -> None:
    driver = DriverProcess({**router.env(), "STAIR_ARM_CAN_PORT": str(free_port())})
    try:
        assert driver.wait_for("again in 2 s", timeout=10.0)  # the second attempt failed
        time.sleep(1.0)
        assert driver.stop(signal.SIGTERM) < 1.0
    finally:
        driver.kill()
    attempts = [line for line in driver.lines if "cannot reach the arm" in line]
    assert 2 <= len(attempts) <= 3
    assert len(driver.lines) <= len(attempts) + 2, driver.lines[:10]


def test_sigterm_during_bring_up_ends_the_driver_with_the_arm_idle(
    router: BusConfig, sim_bus: SimBus
) -> None:
    # the pucks' wake-up (30 s): a long step of the bring-up
    env = {**driver_env(router, sim_bus, "30"), "STAIR_ARM_USE_HAND": "false"}
    driver = DriverProcess(env)
    try:
        assert driver.wait_for("waking pucks", timeout=15.0)
        assert driver.stop(signal.SIGTERM) < 1.0
    finally:
        driver.kill()
    assert sim_bus.arm.idle
    assert not any("arm driver up" in line for line in driver.lines)


def test_sigint_while_running_ends_the_driver_promptly_with_the_arm_idle(
    router: BusConfig, sim_bus: SimBus
) -> None:
    env = driver_env(router, sim_bus, "0.05")
    driver = DriverProcess(env)
    try:
        assert driver.wait_for("arm driver up", timeout=15.0)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and sim_bus.arm.idle:  # held once auto-activated
            time.sleep(0.02)
        assert not sim_bus.arm.idle
        # from now on nobody presses Shift-Activate again (after a fault a loaded machine may
        # cause): the arm ends idle only if the driver idles it
        sim_bus.pucks.settings = dataclasses.replace(
            sim_bus.pucks.settings, auto_activate_after=None
        )
        assert driver.stop(signal.SIGINT) < 3.0
    finally:
        driver.kill()
    assert sim_bus.arm.idle
