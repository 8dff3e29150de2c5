"""The driver against the MuJoCo simulator over real CAN frames: wake-up and enumeration, holding
against gravity, tracking a trajectory, refusing one through a joint limit (issue 6, "Checked by").

Two processes, as deployed: the simulator's (arm_world.WorldProcess: MuJoCo World, virtual
pucks, socketcand server, lockstep) and the driver's (this one: python-can, the 500 Hz loop,
Pinocchio gravity compensation), the driver with the sim profile's settings. One simulator and
one driver serve the whole module; each test leaves the arm holding where it is.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from arm_world import WorldProcess, sim_profile_settings

from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL
from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.errors import TrajectoryError
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common import barrett as bt
from stair_grasp.common.robot import params
from stair_grasp.common.robot.model import arm_model, fk_palm, gravity_torques

pytestmark = pytest.mark.integration
log = logging.getLogger(__name__)

HOLD_TIME = 10.0  # s, wall and simulated
MAX_PALM_DRIFT = 1e-3  # m
MAX_TRACKING_ERROR = 0.05  # rad, the largest joint error along the trajectory


@dataclass
class Arm:
    world: WorldProcess
    driver: ArmDriver
    updates: list[CommandUpdate]

    def final(self, command_id: str, timeout: float) -> CommandUpdate:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            done = [u for u in self.updates if u.id == command_id and u.state != "executing"]
            if done:
                return done[-1]
            time.sleep(0.01)
        raise AssertionError(f"{command_id} did not end within {timeout} s")


@pytest.fixture(scope="module")
def arm() -> Iterator[Arm]:
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    world = WorldProcess(params.WAM_READY)
    updates: list[CommandUpdate] = []
    driver = ArmDriver(sim_profile_settings(*world.address), on_update=updates.append)
    try:
        driver.connect()
        assert driver.wait_active(5.0)
        yield Arm(world, driver, updates)
    finally:
        driver.close()
        world.close()
        sys.setswitchinterval(before)


def palm(q: np.ndarray) -> np.ndarray:
    """Palm position (m) in `base`: Pinocchio FK on the shared robot description."""
    return np.asarray(fk_palm(arm_model(), q).translation)


def test_the_driver_wakes_and_enumerates_the_simulated_pucks(arm: Arm) -> None:
    driver = arm.driver
    nodes = [*params.WAM_PUCK_IDS, params.SAFETY_MODULE_ID, *params.HAND_PUCK_IDS]
    assert driver.enumerated == dict.fromkeys(nodes, int(bt.Status.RESET))  # all asleep, no more
    kinds = {n: (i.vers, i.role & bt.ROLE_MASK) for n, i in driver.pucks.items()}
    assert kinds == {
        **dict.fromkeys(params.WAM_PUCK_IDS, (200, bt.Role.MOTOR)),
        params.SAFETY_MODULE_ID: (197, bt.Role.SAFETY),
        **dict.fromkeys(params.HAND_PUCK_IDS, (200, bt.Role.HAND)),
    }
    assert driver.link is not None
    for node in nodes:
        assert driver.link.get_property(node, 5, 0.05) == bt.Status.READY
    assert driver.limits == {"TL1": 4731, "TL2": 5204, "VL1": 2048, "VL2": 4096}  # read back
    assert driver.hand is not None


def test_holds_the_palm_within_1_mm_against_gravity_for_10_s(arm: Arm) -> None:
    loop = arm.driver.loop
    assert loop is not None
    time.sleep(0.3)  # the catch of the arm that sank a little while braked
    start, c0 = arm.world.ask("state"), loop.cycles
    p0 = palm(loop.state().positions)
    drift, torques, modes = [], [], set()
    t0 = time.monotonic()
    while time.monotonic() - t0 < HOLD_TIME or loop.cycles - c0 < HOLD_TIME / loop.settings.period:
        time.sleep(0.02)
        s = loop.state()
        drift.append(float(np.linalg.norm(palm(s.positions) - p0)))
        torques.append(s.torques - gravity_torques(s.positions))
        modes.add(s.mode)
    end = arm.world.ask("state")
    simulated = end["clock"] - start["clock"]
    true_drift = float(np.linalg.norm(palm(end["q"]) - palm(start["q"])))
    log.info(
        "palm drift over %.1f s wall, %.1f s simulated: %.3f mm (encoders, max), %.3f mm (world)",
        time.monotonic() - t0,
        simulated,
        max(drift) * 1e3,
        true_drift * 1e3,
    )
    assert modes == {"hold"}
    assert simulated >= HOLD_TIME - 0.01
    assert max(drift) <= MAX_PALM_DRIFT, f"{max(drift) * 1e3:.3f} mm"
    assert true_drift <= MAX_PALM_DRIFT, f"{true_drift * 1e3:.3f} mm"
    # what holds it is the gravity compensation (Pinocchio RNEA), not a PID error
    assert np.abs(np.median(torques, axis=0)).max() < 2.0


def test_tracks_a_trajectory_and_reports_its_maximum_joint_error(arm: Arm) -> None:
    loop = arm.driver.loop
    assert loop is not None
    q0 = loop.state().positions
    goal = q0 + np.array([0.4, 0.3, 0.2, -0.3, 0.3, 0.3, 0.3])
    waypoints = np.stack([q0, 0.5 * (q0 + goal) + 0.1, goal])
    traj = plan(
        np.array([0.0, 0.8, 1.6]), waypoints, params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
    )
    loop.heartbeat()
    seq0 = loop.cycles
    loop.run_trajectory("track", traj)
    sampled = []  # the error at states seen meanwhile, on the trajectory's cycle clock
    while not any(u.id == "track" and u.state != "executing" for u in arm.updates):
        loop.heartbeat()
        time.sleep(0.02)
        s = loop.state()
        t = (s.seq - seq0) * loop.settings.period
        if s.active_command == "track" and t <= traj.duration:
            sampled.append(float(np.abs(traj.sample(t)[0] - s.positions).max()))
    final = arm.final("track", 1.0)
    end = arm.world.ask("state")
    log.info(
        "tracking: reported max joint error %.2f mrad, sampled %.2f mrad, final %.2f mrad",
        final.max_error * 1e3,
        max(sampled) * 1e3,
        np.abs(end["q"] - goal).max() * 1e3,
    )
    assert final.state == "succeeded", final
    assert 0.0 < final.max_error <= MAX_TRACKING_ERROR
    # the report covers every cycle: no state seen along the way was further off (the loop's
    # seq and its trajectory clock may differ by the one cycle it started on)
    assert max(sampled) <= final.max_error + 2e-3
    assert np.abs(end["q"] - goal).max() < 0.02  # the simulator's joints, not the encoders


def test_a_trajectory_through_a_joint_limit_is_refused_and_the_arm_stays(arm: Arm) -> None:
    loop = arm.driver.loop
    assert loop is not None
    q0 = loop.state().positions
    before = arm.world.ask("state")["q"]
    vmax, amax = params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
    beyond = q0.copy()
    beyond[3] = params.WAM_UPPER[3] + 0.2  # J4 past its upper limit halfway, back at the end
    through = plan(np.array([0.0, 1.0, 2.0]), np.stack([q0, beyond, q0]), vmax, amax)
    with pytest.raises(TrajectoryError, match="limits of joint 4"):
        loop.run_trajectory("through", through)
    out = q0.copy()
    out[1] = params.WAM_UPPER[1] + 0.3  # J2 ends outside
    with pytest.raises(TrajectoryError, match="limits of joint 2"):
        loop.run_trajectory("out", plan(np.array([0.0, 1.0]), np.stack([q0, out]), vmax, amax))
    time.sleep(0.2)
    state = loop.state()
    assert state.mode == "hold" and state.active_command == ""
    assert not any(u.id in ("through", "out") for u in arm.updates)
    assert np.abs(arm.world.ask("state")["q"] - before).max() < 1e-3
