"""How a motion ends: holding at its goal, or where the arm stopped when something blocked it."""

from __future__ import annotations

import numpy as np

from stair_grasp.arm_driver.control import NOT_REACHED, CommandUpdate, ControlLoop, _Motion
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common.robot import params


def started() -> tuple[ControlLoop, _Motion, list[CommandUpdate]]:
    updates: list[CommandUpdate] = []
    loop = ControlLoop(
        None,  # type: ignore[arg-type]
        None,  # type: ignore[arg-type]
        ArmDriverSettings(),
        lambda q: np.zeros_like(q),
        updates.append,
    )
    q0 = params.WAM_READY
    trajectory = plan(
        np.array([0.0, 1.0]),
        np.stack([q0, q0 + 0.2]),
        params.WAM_MAX_VELOCITY,
        params.WAM_MAX_ACCELERATION,
    )
    motion = _Motion("m", trajectory, started=0.0)
    loop._motion = motion
    return loop, motion, updates


def test_a_reached_goal_is_held() -> None:
    loop, motion, updates = started()
    loop._finish(motion, 0.001)
    assert updates[-1].state == "succeeded"
    np.testing.assert_allclose(loop._hold_q, params.WAM_READY + 0.2)


def test_a_blocked_motion_holds_where_the_arm_stopped() -> None:
    loop, motion, updates = started()
    loop._finish(motion, 0.036)
    assert updates[-1].state == "aborted"
    assert updates[-1].reason == f"{NOT_REACHED}: 0.036 rad off after settling"
    assert loop._hold_q is None and loop._motion is None  # the next cycle holds the arm's q
