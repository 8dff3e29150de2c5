"""The driver holds the MuJoCo WAM against gravity and tracks a trajectory, through real CAN frames.

Real parts end to end, in two processes as deployed: the simulator's (MuJoCo World, virtual pucks,
socketcand server) and the driver's (python-can, the 500 Hz loop, Pinocchio gravity compensation).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common.robot import params
from stair_grasp.common.robot.model import gravity_torques

pytestmark = pytest.mark.integration


@pytest.fixture
def driver_on_world(
    world_process: tuple[str, int],
) -> Iterator[tuple[ArmDriver, list[CommandUpdate]]]:
    host, port = world_process
    updates: list[CommandUpdate] = []
    # Timing is bench/arm.py's business; on a shared, loaded machine late cycles must not abort
    # the motion this test is about.
    settings = ArmDriverSettings(
        can_host=host,
        can_port=port,
        wake_time=0.05,
        missed_cycles_to_hold=1_000_000,
        max_stall=10.0,
    )
    with ArmDriver(settings, on_update=updates.append) as driver:
        assert driver.wait_active(3.0)
        yield driver, updates


def test_holds_against_gravity_and_tracks(
    driver_on_world: tuple[ArmDriver, list[CommandUpdate]],
) -> None:
    driver, updates = driver_on_world
    assert driver.loop is not None
    q0 = driver.loop.state().positions
    assert np.allclose(q0, params.WAM_READY, atol=0.15)  # braked, it sinks a little
    time.sleep(0.3)
    samples = []
    for _ in range(20):
        samples.append(driver.loop.state())
        time.sleep(0.01)
    assert np.abs(samples[-1].positions - q0).max() < 0.05
    # what holds the arm is gravity compensation (Pinocchio RNEA on the shared URDF), not PID error
    torques = np.median([s.torques for s in samples], axis=0)
    assert np.abs(torques - gravity_torques(samples[-1].positions)).max() < 2.0
    goal = q0 + np.array([0.4, 0.3, 0.2, -0.3, 0.3, 0.3, 0.3])
    traj = plan(
        np.array([0.0, 1.2]),
        np.stack([q0, goal]),
        params.WAM_MAX_VELOCITY,
        params.WAM_MAX_ACCELERATION,
    )
    driver.loop.heartbeat()
    driver.loop.run_trajectory("m", traj)
    t0, errors = time.monotonic(), []
    while (
        not any(u.id == "m" and u.state != "executing" for u in updates)
        and time.monotonic() - t0 < 4.0
    ):
        driver.loop.heartbeat()
        time.sleep(0.02)
        desired, _, _ = traj.sample(time.monotonic() - t0)
        errors.append(np.abs(desired - driver.loop.state().positions).max())
    final = [u for u in updates if u.id == "m"][-1]
    assert final.state == "succeeded", final
    time.sleep(0.02)
    assert np.abs(driver.loop.state().positions - goal).max() < 0.02
    assert max(errors) < 0.05
