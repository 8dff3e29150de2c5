"""The watchdog's hold/idle decisions and the trajectory checks; the settings object."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.arm_driver.errors import SettingsError, TrajectoryError
from stair_grasp.arm_driver.safety import Action, Watchdog, check_trajectory
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common.ramps import minimum_jerk
from stair_grasp.common.robot import params

S = ArmDriverSettings(
    missed_cycles_to_hold=3,
    lost_replies_hold_after=0.004,
    lost_replies_idle_after=0.01,
    hold_before_idle=1.0,
)
OK = {
    "lateness": 0.0,
    "positions_ok": True,
    "too_fast": False,
    "tracking": False,
    "heartbeat_age": 0.0,
}


def test_a_quiet_cycle_needs_nothing() -> None:
    assert Watchdog(S).check(0.0, **OK) == (Action.NONE, [])


def test_missed_deadlines_hold_then_idle() -> None:
    wd = Watchdog(S)
    late = {**OK, "lateness": 0.003}  # more than one period (2 ms) late
    assert wd.check(0.0, **late)[0] is Action.NONE
    assert wd.check(0.002, **{**OK, "lateness": 0.001})[0] is Action.NONE  # on time: count restarts
    assert wd.check(0.004, **late)[0] is Action.NONE
    assert wd.check(0.006, **late)[0] is Action.NONE
    assert wd.check(0.008, **late) == (Action.HOLD, ["missed control deadlines"])
    assert wd.check(0.5, **late)[0] is Action.HOLD
    assert wd.check(1.01, **late)[0] is Action.IDLE
    assert wd.check(1.02, **OK)[0] is Action.NONE


def test_one_long_stall_holds() -> None:
    action, causes = Watchdog(S).check(0.0, **{**OK, "lateness": 0.15})
    assert action is Action.HOLD and causes == ["control loop stalled for 150 ms"]


def test_lost_replies_pause_then_idle_by_the_time_since_the_last_positions() -> None:
    wd = Watchdog(S)
    lost = {**OK, "positions_ok": False}
    assert wd.check(0.0, **OK)[0] is Action.NONE
    actions = [wd.check(t, **lost)[0] for t in (0.002, 0.003, 0.004, 0.009, 0.010)]
    assert actions == [Action.NONE, Action.NONE, Action.PAUSE, Action.PAUSE, Action.IDLE]
    assert wd.check(0.012, **lost)[1] == ["CAN position replies stopped"]
    wd.reset()  # after idling: the pucks are still silent, since 0.0
    assert wd.check(0.014, **lost)[0] is Action.IDLE and wd.silent_for(0.014) == 0.014
    assert wd.check(0.016, **OK) == (Action.NONE, []) and wd.silent_for(0.016) == 0.0


def test_late_cycles_notice_silent_pucks_no_later() -> None:
    """Two lost cycles 3 ms apart (a loaded host) pause as soon as 4 ms have passed."""
    wd = Watchdog(S)
    wd.check(0.0, **OK)
    lost = {**OK, "positions_ok": False}
    assert wd.check(0.003, **lost)[0] is Action.NONE
    assert wd.check(0.006, **lost)[0] is Action.PAUSE


def test_lost_replies_with_another_cause_abort_the_motion() -> None:
    wd = Watchdog(S)
    wd.check(0.0, **OK)
    both = {**OK, "positions_ok": False, "tracking": True, "heartbeat_age": 5.0}
    action, causes = wd.check(0.005, **both)
    assert action is Action.HOLD
    assert causes == ["CAN position replies stopped", "lost the commander's heartbeat"]


def test_lost_heartbeat_holds_only_while_tracking_and_stays_until_it_returns() -> None:
    wd = Watchdog(S)
    assert wd.check(0.0, **{**OK, "heartbeat_age": 5.0})[0] is Action.NONE  # not moving
    hold = wd.check(0.1, **{**OK, "heartbeat_age": 5.0, "tracking": True})
    assert hold == (Action.HOLD, ["lost the commander's heartbeat"])
    assert wd.check(0.2, **{**OK, "heartbeat_age": 5.1})[0] is Action.HOLD  # latched after abort
    assert wd.check(1.2, **{**OK, "heartbeat_age": 6.0})[0] is Action.IDLE
    assert wd.check(1.3, **OK)[0] is Action.NONE


def test_too_fast_holds_when_it_lasts() -> None:
    wd = Watchdog(S)
    fast = {**OK, "too_fast": True}
    actions = [wd.check(i * 0.002, **fast)[0] for i in range(S.fast_cycles_to_hold)]
    assert actions == [Action.NONE] * (S.fast_cycles_to_hold - 1) + [Action.HOLD]


def _traj(a: np.ndarray, b: np.ndarray):  # type: ignore[no-untyped-def]
    return plan(
        np.array([0.0, 2.0]), np.stack([a, b]), params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
    )


def test_trajectory_checks() -> None:
    q = params.WAM_READY
    check_trajectory(_traj(q, q + 0.1), q + 0.01, 0.05)
    with pytest.raises(TrajectoryError, match=r"starts 0\.200 rad from the arm at joint 1"):
        check_trajectory(_traj(q, q), q + np.array([0.2, 0, 0, 0, 0, 0, 0]), 0.05)
    beyond = q.copy()
    beyond[3] = 3.2
    with pytest.raises(
        TrajectoryError,
        match=r"joint 4 \[-0\.90, 3\.10\] rad: 3\.1\d{3} at \d\.\d\d s \(it starts at 2\.2000\)",
    ):
        check_trajectory(_traj(q, beyond), q, 0.05)
    home = params.WAM_HOME.copy()
    home[1] = params.WAM_LOWER[1] - 0.004  # resting a hair past the J2 stop
    check_trajectory(_traj(home, params.WAM_READY), home, 0.05)  # moving back in: fine
    deeper = home.copy()
    deeper[1] -= 0.1
    with pytest.raises(TrajectoryError, match="joint 2"):
        check_trajectory(_traj(home, deeper), home, 0.05)


def test_a_start_past_a_limit_may_fade_back_while_the_joint_holds() -> None:
    # From home, 0.5 mrad past J4's limit: J1 turns while J4's offset fades out over 0.2 s, as
    # the executive sends it; the quintics between the samples wiggle by ~1e-8 rad past the start
    t = np.arange(0.0, 1.0 + 1e-9, 0.02)
    positions = np.tile(params.WAM_HOME, (len(t), 1))
    positions[:, 0] = 0.3 * minimum_jerk(t)
    positions[:, 3] = params.WAM_UPPER[3] + 5e-4 * (1.0 - minimum_jerk(np.clip(t / 0.2, 0, 1)))
    trajectory = plan(t, positions, params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION)
    check_trajectory(trajectory, positions[0], 0.05)


def test_settings_from_env_and_transport() -> None:
    s = ArmDriverSettings.from_env(
        {"STAIR_ARM_CAN_INTERFACE": "socketcan", "STAIR_ARM_USE_HAND": "no"}
    )
    assert s.can_kwargs() == {"interface": "socketcan", "channel": "can0"}
    pcan = ArmDriverSettings.from_env(
        {"STAIR_ARM_CAN_INTERFACE": "pcan", "STAIR_ARM_CAN_CHANNEL": "PCAN_USBBUS1"}
    )
    assert pcan.can_kwargs() == {
        "interface": "pcan",
        "channel": "PCAN_USBBUS1",
        "bitrate": 1_000_000,
    }
    assert not s.use_hand
    d = ArmDriverSettings.from_env({})
    expected = {"interface": "socketcand", "channel": "can0", "host": "127.0.0.1"}
    assert d.can_kwargs() == {**expected, "port": 29536, "tcp_tune": True}
    with pytest.raises(SettingsError):
        ArmDriverSettings.from_env({"STAIR_ARM_CONTROL_RATE": "fast"})
    with pytest.raises(SettingsError):
        ArmDriverSettings(reply_timeout=0.01)
