"""Cutting the CAN bus while the arm moves in the MuJoCo simulator: the control loop notices
within 50 ms (the motion pauses, the commander is told), aborts the motion once the silence lasts
to idle, and the arm stops (issue 6, "Checked by").

The driver reaches the simulator's socketcand server through arm_world.CanCable, a relay that
silently drops every byte once cut, both ways, as a severed cable does: no error, no EOF, just no
replies. What stops the arm then is the robot's own safety: the pucks get no torque frames, the
safety module's heartbeat fault idles them and the shorted windings brake the joints.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from arm_world import WorldProcess, sim_profile_settings

from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL
from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common import barrett as bt
from stair_grasp.common.robot import params
from stair_grasp.common.robot.model import gravity_torques
from stair_grasp.simulator.world import WorldSettings

pytestmark = pytest.mark.integration
log = logging.getLogger(__name__)

NOTICE_WITHIN = 0.05  # s from the cut to the loop's pausing the motion
STOPPED_SPEED = 0.01  # rad/s of slack over the braked sag


@pytest.fixture
def cabled_world() -> Iterator[WorldProcess]:
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    world = WorldProcess(params.WAM_READY, cable=True)
    try:
        yield world
    finally:
        world.close()
        sys.setswitchinterval(before)


def motion_ends(
    updates: list[tuple[float, CommandUpdate]], command_id: str
) -> list[tuple[float, CommandUpdate]]:
    return [(t, u) for t, u in updates if u.id == command_id and u.state != "executing"]


def test_a_cut_bus_is_noticed_within_50_ms_and_the_arm_stops(cabled_world: WorldProcess) -> None:
    world = cabled_world
    updates: list[tuple[float, CommandUpdate]] = []
    settings = sim_profile_settings(*world.address)  # silence noticed after the default 20 ms
    assert settings.lost_replies_hold_after == ArmDriverSettings.lost_replies_hold_after
    with ArmDriver(settings, on_update=lambda u: updates.append((time.monotonic(), u))) as driver:
        assert driver.wait_active(5.0) and driver.loop is not None
        loop = driver.loop
        q0 = loop.state().positions
        goal = q0 + np.array([0.8, 0.4, 0.0, -0.4, 0.0, 0.4, 0.0])
        traj = plan(
            np.array([0.0, 2.0]),
            np.stack([q0, goal]),
            params.WAM_MAX_VELOCITY,
            params.WAM_MAX_ACCELERATION,
        )
        beating = threading.Event()
        beats = threading.Thread(
            target=lambda: [loop.heartbeat() for _ in iter(lambda: beating.wait(0.05), True)],
            daemon=True,
        )
        loop.heartbeat()
        beats.start()
        try:
            loop.run_trajectory("cut", traj)
            # Under way at speed: the cycles clock runs the trajectory slower on a slow machine,
            # so wait for the speed, not for a time.
            deadline, moving = time.monotonic() + 5.0, world.ask("state")
            while np.abs(moving["qd"]).max() <= 0.3 and time.monotonic() < deadline:
                time.sleep(0.02)
                moving = world.ask("state")
            assert loop.state().active_command == "cut"
            t_cut = world.ask("cut")
            deadline = time.monotonic() + settings.lost_replies_idle_after + 2.0
            while time.monotonic() < deadline and not (ends := motion_ends(updates, "cut")):
                time.sleep(0.005)
            assert ends, "the motion did not end"
            t_abort, final = ends[0]
            paused = [  # a loaded machine may have paused (and resumed) the motion before
                (t, u)
                for t, u in updates
                if u.id == "cut" and u.reason.startswith("paused") and t >= t_cut
            ]
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline and loop.state().mode != "disconnected":
                time.sleep(0.005)
            mode, faults = loop.state().mode, loop.state().faults
        finally:
            beating.set()
            beats.join()
        # the robot's side: no torque frames, so the safety module idles the pucks (brakes on)
        deadline, rest = time.monotonic() + 5.0, world.ask("state")
        while time.monotonic() < deadline and rest["safety_mode"] != bt.SafetyMode.IDLE:
            time.sleep(0.02)
            rest = world.ask("state")
        time.sleep(0.3)
        rest = world.ask("state")
    assert paused, "the motion was never paused"
    notice = paused[0][0] - t_cut
    # braked, a joint only sags under gravity: at about its gravity torque over the brake damping
    sag = np.abs(gravity_torques(rest["q"])) / WorldSettings().brake_damping
    log.info(
        "cut: noticed %.1f ms after the cut (%s), the motion aborted %.0f ms after it (%s); "
        "safety module: %s; joint speeds %s rad/s at the cut, %s braked (sag under gravity %s)",
        notice * 1e3,
        paused[0][1].reason,
        (t_abort - t_cut) * 1e3,
        final.reason,
        rest["fault"],
        np.abs(moving["qd"]).round(3),
        np.abs(rest["qd"]).round(3),
        sag.round(3),
    )
    assert paused[0][1].reason == "paused: CAN position replies stopped"
    assert 0.0 < notice <= NOTICE_WITHIN, f"{notice * 1e3:.1f} ms"
    assert final.state == "aborted" and "CAN position replies stopped" in final.reason, final
    assert t_abort - t_cut <= settings.lost_replies_idle_after + 0.5
    assert mode == "disconnected" and "CAN position replies stopped" in faults
    assert rest["safety_mode"] == bt.SafetyMode.IDLE and rest["fault"] == "heartbeat fault"
    assert np.abs(moving["qd"]).max() > 0.3  # it was moving fast ...
    assert (np.abs(rest["qd"]) <= 1.2 * sag + STOPPED_SPEED).all()  # ... and now it is stopped
