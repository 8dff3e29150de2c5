"""The trajectory clock: wall time on a robot, one period per control cycle in lockstep; it stands
still while the watchdog pauses the motion (CAN position replies stopped)."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.arm_driver.control import ControlLoop, _Motion
from stair_grasp.arm_driver.errors import SettingsError
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common.robot import params


def loop_and_motion(clock: str) -> tuple[ControlLoop, _Motion]:
    settings = ArmDriverSettings(trajectory_clock=clock)
    loop = ControlLoop(None, None, settings, lambda q: np.zeros_like(q))  # type: ignore[arg-type]
    q0 = params.WAM_READY
    goal = q0 + 0.3
    trajectory = plan(
        np.array([0.0, 1.0]),
        np.stack([q0, goal]),
        params.WAM_MAX_VELOCITY,
        params.WAM_MAX_ACCELERATION,
    )
    return loop, _Motion("m", trajectory, started=100.0, reported=100.0)


def test_with_the_cycle_clock_each_cycle_advances_one_period_however_late() -> None:
    loop, motion = loop_and_motion("cycles")
    period = loop.settings.period
    # cycles 0.1 s apart on the wall clock (a loaded machine): the target moves 2 ms per cycle
    for k in range(5):
        q_d, qd_d = loop._setpoint(100.0 + 0.1 * k, params.WAM_READY, motion)
        expected, expected_v, _ = motion.trajectory.sample(k * period)
        np.testing.assert_allclose(q_d, expected)
        np.testing.assert_allclose(qd_d, expected_v)
    assert motion.cycles == 5


def test_with_the_wall_clock_the_target_follows_the_time_since_the_start() -> None:
    loop, motion = loop_and_motion("wall")
    q_d, _ = loop._setpoint(100.4, params.WAM_READY, motion)
    np.testing.assert_allclose(q_d, motion.trajectory.sample(0.4)[0])


def test_a_paused_motion_stands_still_and_resumes_where_it_stopped_on_either_clock() -> None:
    loop, motion = loop_and_motion("cycles")
    period = loop.settings.period
    for k in range(2):
        loop._setpoint(100.0 + k * period, params.WAM_READY, motion)
    loop._paused = True
    held = [loop._setpoint(100.01 + k, params.WAM_READY, motion) for k in range(3)]
    for q_d, qd_d in held:
        np.testing.assert_allclose(q_d, motion.trajectory.sample(2 * period)[0])
        assert not qd_d.any()  # the setpoint does not move
    loop._paused = False
    for k in range(2):  # on from where it stood
        q_d, _ = loop._setpoint(104.0 + k * period, params.WAM_READY, motion)
        np.testing.assert_allclose(q_d, motion.trajectory.sample((2 + k) * period)[0])

    loop, motion = loop_and_motion("wall")
    loop._setpoint(100.2, params.WAM_READY, motion)
    loop._paused = True
    for now in (100.3, 100.4, 100.5):  # 0.3 s paused
        q_d, _ = loop._setpoint(now, params.WAM_READY, motion)
        np.testing.assert_allclose(q_d, motion.trajectory.sample(0.2)[0])
    loop._paused = False
    q_d, _ = loop._setpoint(100.6, params.WAM_READY, motion)
    np.testing.assert_allclose(q_d, motion.trajectory.sample(0.3)[0])


def test_the_clock_is_a_setting() -> None:
    assert ArmDriverSettings().trajectory_clock == "wall"
    env = {"STAIR_ARM_TRAJECTORY_CLOCK": "cycles"}
    assert ArmDriverSettings.from_env(env).trajectory_clock == "cycles"
    with pytest.raises(SettingsError, match="trajectory_clock"):
        ArmDriverSettings(trajectory_clock="sundial")


def test_only_a_cycle_clocked_loop_may_wait_longer_than_a_period_for_replies() -> None:
    """On the wall clock a robot's next cycle is due: its replies must come within one period.
    A lockstep simulator's world waits for the loop, so waiting for its replies is allowed."""
    with pytest.raises(SettingsError, match="shorter than one control period"):
        ArmDriverSettings(reply_timeout=0.01)
    assert ArmDriverSettings(reply_timeout=0.01, trajectory_clock="cycles").reply_timeout == 0.01
