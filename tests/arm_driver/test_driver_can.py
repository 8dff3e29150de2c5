"""The arm driver over real python-can socketcand frames, virtual pucks and a fake physics."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from dataclasses import replace

import can
import numpy as np
import pytest
from arm_fakes import SimBus, fake_gravity, running_sim

from stair_grasp.arm_driver.control import CommandUpdate, ControlLoop
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.errors import ArmDriverError, SafetyError, TrajectoryError
from stair_grasp.arm_driver.hand_control import HandRequest
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common import barrett as bt
from stair_grasp.common.barrett_properties import Prop
from stair_grasp.common.robot import params


@contextlib.contextmanager
def heartbeats(loop: ControlLoop) -> Iterator[None]:
    """What the executive does while the arm moves for it: a heartbeat every 50 ms."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(0.05):
            loop.heartbeat()

    loop.heartbeat()
    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


class Updates:
    def __init__(self) -> None:
        self.items: list[CommandUpdate] = []
        self.cv = threading.Condition()

    def __call__(self, update: CommandUpdate) -> None:
        with self.cv:
            self.items.append(update)
            self.cv.notify_all()

    def final(self, command_id: str, timeout: float) -> CommandUpdate:
        done = ("succeeded", "aborted", "canceled")
        with self.cv:
            self.cv.wait_for(
                lambda: any(u.id == command_id and u.state in done for u in self.items), timeout
            )
            return next(u for u in reversed(self.items) if u.id == command_id)


def test_bring_up_hold_and_track(sim_bus: SimBus) -> None:
    updates = Updates()
    with ArmDriver(sim_bus.settings, gravity=fake_gravity, on_update=updates) as driver:
        assert driver.limits == {"TL1": 4731, "TL2": 5204, "VL1": 2048, "VL2": 4096}
        assert driver.wait_active(2.0)
        assert driver.loop is not None
        q0 = driver.loop.state().positions
        assert np.allclose(q0, sim_bus.arm.q, atol=2e-3)
        time.sleep(0.3)
        assert np.abs(sim_bus.arm.joint_positions() - q0).max() < 0.01  # holds against "gravity"
        goal = q0 + np.array([0.3, 0.2, 0, -0.2, 0, 0, 0])
        traj = plan(
            np.array([0.0, 0.8]),
            np.stack([q0, goal]),
            params.WAM_MAX_VELOCITY,
            params.WAM_MAX_ACCELERATION,
        )
        with heartbeats(driver.loop):
            driver.loop.run_trajectory("t1", traj)
            final = updates.final("t1", 4.0)
        assert final.state == "succeeded", final
        assert any(u.state == "executing" for u in updates.items)
        assert np.abs(sim_bus.arm.joint_positions() - goal).max() < 0.02
        assert final.max_error < 0.1


def test_refused_trajectories(sim_bus: SimBus) -> None:
    with ArmDriver(sim_bus.settings, gravity=fake_gravity) as driver:
        assert driver.wait_active(2.0) and driver.loop is not None
        q0 = driver.loop.state().positions
        vmax, amax = params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
        far = plan(np.array([0.0, 1.0]), np.stack([q0 + 0.3, q0 + 0.4]), vmax, amax)
        with pytest.raises(TrajectoryError, match="starts"):
            driver.loop.run_trajectory("far", far)
        out = q0.copy()
        out[1] = 2.5
        with pytest.raises(TrajectoryError, match="limits of joint 2"):
            driver.loop.run_trajectory(
                "out", plan(np.array([0.0, 1.0]), np.stack([q0, out]), vmax, amax)
            )
        updates: list[CommandUpdate] = []
        driver.loop.on_update = updates.append
        driver.loop.heartbeat()
        driver.loop.run_trajectory(
            "c", plan(np.array([0.0, 2.0]), np.stack([q0, q0 + 0.2]), vmax, amax)
        )
        assert not driver.loop.cancel("someone-else")
        assert driver.loop.cancel("c", "changed my mind")
        assert updates[-1] == CommandUpdate(
            "c", "canceled", reason="changed my mind", max_error=updates[-1].max_error
        )
        driver.loop.estop("test")
        time.sleep(0.15)
        assert driver.loop.state().mode == "estop"
        with pytest.raises(SafetyError):
            driver.loop.run_trajectory(
                "after", plan(np.array([0.0, 1.0]), np.stack([q0, q0]), vmax, amax)
            )


def test_velocity_fault_idles_the_arm_and_aborts_the_motion(sim_bus: SimBus) -> None:
    updates = Updates()
    with ArmDriver(sim_bus.settings, gravity=fake_gravity, on_update=updates) as driver:
        assert driver.wait_active(2.0) and driver.loop is not None
        q0 = driver.loop.state().positions
        goal = q0 + np.array([0.2, 0, 0, 0, 0, 0, 0])
        driver.loop.heartbeat()
        driver.loop.run_trajectory(
            "v",
            plan(
                np.array([0.0, 2.0]),
                np.stack([q0, goal]),
                params.WAM_MAX_VELOCITY,
                params.WAM_MAX_ACCELERATION,
            ),
        )
        sim_bus.arm.speed_boost = 2.0
        final = updates.final("v", 2.0)
        assert final.state == "aborted"
        assert "dropped the arm to idle (safety module: velocity fault)" in final.reason
        assert sim_bus.pucks.fault == "velocity fault"
        time.sleep(0.02)  # the next cycle's state
        state = driver.loop.state()
        assert state.mode == "fault" and "safety module: velocity fault" in state.faults


def test_lost_heartbeat_aborts_the_motion(sim_bus: SimBus) -> None:
    updates = Updates()
    with ArmDriver(sim_bus.settings, gravity=fake_gravity, on_update=updates) as driver:
        assert driver.wait_active(2.0) and driver.loop is not None
        q0 = driver.loop.state().positions
        goal = q0 + np.array([0.3, 0, 0, 0, 0, 0, 0])
        driver.loop.run_trajectory(
            "h",
            plan(
                np.array([0.0, 3.0]),
                np.stack([q0, goal]),
                params.WAM_MAX_VELOCITY,
                params.WAM_MAX_ACCELERATION,
            ),
        )
        final = updates.final("h", 2.0)
        assert final.state == "aborted" and "heartbeat" in final.reason
        time.sleep(0.02)  # the next cycle's state
        assert driver.loop.state().mode == "hold"


def test_hand_initialises_closes_until_stalled_and_moves(sim_bus: SimBus) -> None:
    updates = Updates()
    sim_bus.arm.finger_block[:] = [0.5, 0.6, 0.7, np.inf]  # an object stops the fingers
    with ArmDriver(sim_bus.settings, gravity=fake_gravity, on_update=updates) as driver:
        assert driver.hand is not None
        driver.hand.submit(HandRequest("c", "close"))
        final = updates.final("c", 8.0)
        assert final.state == "succeeded", final
        assert driver.hand.initialized
        time.sleep(0.05)
        q = driver.hand_positions()
        assert q[0] == pytest.approx(0.5, abs=0.01) and q[1] == pytest.approx(0.6, abs=0.01)
        assert q[2] == pytest.approx(0.7, abs=0.01)
        driver.hand.submit(HandRequest("m", "move", spread=1.2, fingers=np.array([0.2, 0.2, 0.2])))
        assert updates.final("m", 5.0).state == "succeeded"
        assert sim_bus.arm.fingers[3] == pytest.approx(1.2, abs=0.02)
        with pytest.raises(ArmDriverError):
            driver.hand.submit(HandRequest("bad", "move", spread=4.0))


def test_an_arm_that_is_not_zeroed_is_zeroed_at_home() -> None:
    """Start-up as libbarrett: the pucks count from where they powered up, so the driver tells
    them the arm rests at WAM_HOME (IFAULT first), then marks the safety module zeroed."""
    with running_sim(params.WAM_HOME.copy(), zeroed=False) as sim:
        assert sim.pucks.safety.values[Prop.ZERO] == 0
        sim.pucks.wam[1].offset = 5000  # the encoders were not at home at power-up
        with ArmDriver(sim.settings, gravity=fake_gravity) as driver:
            assert driver.loop is not None
            assert sim.pucks.safety.values[Prop.ZERO] == 1
            assert np.allclose(driver.loop.state().positions, params.WAM_HOME, atol=2e-3)


def test_a_world_reset_under_the_pucks_is_followed_without_a_jerk(sim_bus: SimBus) -> None:
    """The simulator idles the arm (idle_arm), moves it, and the simulated operator re-activates:
    the driver must hold the new position, not pull the arm back to the old one."""
    with ArmDriver(sim_bus.settings, gravity=fake_gravity) as driver:
        assert driver.wait_active(2.0) and driver.loop is not None
        # The operator re-activates 0.5 s after the drop, not the fixture's 0.1 s: a loaded
        # machine's driver, polling the safety module every 25 cycles, may miss a shorter idle.
        sim_bus.pucks.settings = replace(sim_bus.pucks.settings, auto_activate_after=0.5)
        sim_bus.pucks.idle_arm("world reset")
        # The driver notices the idle at its next safety poll; the world moves the arm after that
        # (moved first, a loaded machine's driver may see the jump as a velocity fault first).
        deadline = time.monotonic() + 2.0
        while driver.loop.state().mode != "fault" and time.monotonic() < deadline:
            time.sleep(0.005)
        assert driver.loop.state().mode == "fault"
        with sim_bus.arm._lock:
            before = sim_bus.arm.q.copy()
            sim_bus.arm.q = sim_bus.arm.q + np.array([0.3, 0.2, 0.0, -0.2, 0.0, 0.0, 0.0])
            sim_bus.arm.qd[:] = 0.0
        assert driver.wait_active(2.0)
        # Where the re-activation found the arm (idle, it sagged a little under gravity) is held;
        # 0.3 rad away on J1 is where it was before the reset.
        held = sim_bus.arm.joint_positions()
        time.sleep(0.3)
        assert np.abs(sim_bus.arm.joint_positions() - held).max() < 0.02
        assert abs(held[0] - before[0]) > 0.25


def test_when_the_can_server_goes_away_the_arm_reads_disconnected(sim_bus: SimBus) -> None:
    updates = Updates()
    with ArmDriver(sim_bus.settings, gravity=fake_gravity, on_update=updates) as driver:
        assert driver.wait_active(2.0) and driver.loop is not None
        q0 = driver.loop.state().positions
        driver.loop.heartbeat()
        driver.loop.run_trajectory(
            "gone",
            plan(
                np.array([0.0, 2.0]),
                np.stack([q0, q0 + 0.1]),
                params.WAM_MAX_VELOCITY,
                params.WAM_MAX_ACCELERATION,
            ),
        )
        sim_bus.server.stop()
        final = updates.final("gone", 2.0)
        assert final.state == "aborted" and "CAN position replies stopped" in final.reason
        deadline = time.monotonic() + 2.0
        while driver.loop.state().mode != "disconnected" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert driver.loop.state().mode == "disconnected"


def test_a_raw_packed_torque_turns_joint_1_the_way_the_transmission_says(sim_bus: SimBus) -> None:
    """Puck 1 drives J1 through J2MP[0, 0] = -42: a positive puck torque turns J1 negative."""
    host, port = sim_bus.server.address
    with can.Bus(interface="socketcand", channel="can0", host=host, port=port) as bus:
        for node in (*params.WAM_PUCK_IDS, params.SAFETY_MODULE_ID):
            frame = bt.set_frame(node, 5, int(bt.Status.READY))  # wake
            bus.send(
                can.Message(
                    arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False
                )
            )
        time.sleep(0.1)
        # one control cycle's torques: both packed frames (the second completes the cycle and
        # so steps the lockstep fake arm)
        cycle = [
            can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)
            for f in bt.wam_torque_frames([1000, 0, 0, 0, 0, 0, 0])
        ]
        for msg in cycle:
            bus.send(msg)
        assert sim_bus.pucks.press_activate()
        q0 = sim_bus.arm.joint_positions()
        deadline = time.monotonic() + 3.0  # a loaded machine runs the fake arm's thread late
        while True:
            for msg in cycle:
                bus.send(msg)
            time.sleep(0.004)
            moved = sim_bus.arm.joint_positions() - q0
            if abs(moved[0]) > 0.005 or time.monotonic() > deadline:
                break
    expected = params.WAM_J2MP.T @ (np.array([1000, 0, 0, 0, 0, 0, 0]) / params.WAM_IPNM)
    assert np.allclose(sim_bus.arm.tau, expected)  # -42 * 1000 / 2700 N m on J1 alone
    assert moved[0] < -0.005  # the fake J1 feels no gravity: only that torque moved it
