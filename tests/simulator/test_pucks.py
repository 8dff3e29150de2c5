"""Virtual pucks answering host frames, against a recording fake of the physics."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common import barrett as bt
from stair_grasp.common.barrett_pendant import decode_pendant
from stair_grasp.common.robot import params
from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks

P_ID, T_ID, MODE_ID, STAT_ID, CMD_ID = 48, 42, 8, 5, 29


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class RecordingArm:
    """JointIO + HandIO whose state the test sets and whose commands it records."""

    def __init__(self) -> None:
        self.q = np.zeros(7)
        self.qd = np.zeros(7)
        self.speed = 0.0
        self.tau: np.ndarray | None = None
        self.idle: list[bool] = []
        self.fingers = np.zeros(4)
        self.finger_cmd: tuple[np.ndarray, np.ndarray] | None = None
        self.stops = 0

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def joint_velocities(self) -> np.ndarray:
        return self.qd.copy()

    def monitored_speed(self) -> float:
        return self.speed

    def set_joint_torques(self, tau: np.ndarray) -> None:
        self.tau = np.array(tau)

    def set_idle(self, braked: bool) -> None:
        self.idle.append(braked)

    def finger_positions(self) -> np.ndarray:
        return self.fingers.copy()

    def command_fingers(self, targets: np.ndarray, velocities: np.ndarray) -> None:
        self.finger_cmd = (np.array(targets), np.array(velocities))

    def stop_fingers(self) -> None:
        self.stops += 1


def make(**kw: object) -> tuple[VirtualPucks, RecordingArm, Clock]:
    arm, clock = RecordingArm(), Clock()
    kw = {"start_awake": True, "auto_activate_after": None, **kw}
    settings = PuckSettings(**kw)  # type: ignore[arg-type]
    return VirtualPucks(arm, arm, settings, clock=clock), arm, clock


def target(pucks: VirtualPucks, motor: int) -> float | None:
    """The target (rad) of hand motor `motor`'s move under way, if any."""
    assert pucks.hand is not None
    return pucks.hand.motions[motor].target


def activate(pucks: VirtualPucks, clock: Clock) -> None:
    pucks.handle(bt.Frame(0x401, bt.encode_packed_torques([0, 0, 0, 0])))
    assert pucks.press_activate()
    clock.t += 0.001


def test_sleeping_puck_answers_only_monitor_properties_then_wakes() -> None:
    pucks, _, clock = make(start_awake=False)
    assert pucks.handle(bt.get_frame(3, P_ID)) == []
    (stat,) = pucks.handle(bt.get_frame(3, STAT_ID))
    assert stat.arbitration_id == 0x400 | (3 << 5) | 6
    assert bt.decode_reply(stat.data, STAT_ID) == (STAT_ID, 0)
    pucks.handle(bt.set_frame(3, STAT_ID, 2))
    clock.t += 0.01
    assert pucks.handle(bt.get_frame(3, STAT_ID)) == []  # transceiver off while waking
    clock.t += 0.1
    assert bt.decode_reply(pucks.handle(bt.get_frame(3, STAT_ID))[0].data) == (STAT_ID, 2)


def test_vers_and_role_per_node() -> None:
    pucks, _, _ = make()
    vers = {bt.source_of(f.arbitration_id): bt.decode_reply(f.data)[1]
            for n in (1, 10, 11) for f in pucks.handle(bt.get_frame(n, 0))}  # fmt: skip
    assert vers == {1: 200, 10: 197, 11: 200}
    (role,) = pucks.handle(bt.get_frame(10, 1))
    assert bt.decode_reply(role.data)[1] & bt.ROLE_MASK == bt.Role.SAFETY


def test_group_get_p_answers_seven_packed_positions_to_group_3() -> None:
    pucks, arm, _ = make()
    arm.q = np.array([0.1, -0.5, 0.2, 1.0, 0.3, -0.2, 0.4])
    replies = pucks.handle(bt.get_frame(bt.GROUP_WAM, P_ID))
    assert [bt.source_of(f.arbitration_id) for f in replies] == list(range(1, 8))
    assert all(f.arbitration_id & 0x41F == 0x403 and f.dlc == 3 for f in replies)
    counts = np.array([bt.decode_positions(f.data)[0] for f in replies])
    q = params.WAM_M2JP @ (counts * 2 * np.pi / params.CTS)
    assert np.allclose(q, arm.q, atol=2e-4)


def test_set_p_redefines_the_position() -> None:
    pucks, _, _ = make()
    pucks.handle(bt.set_frame(2, P_ID, 12345))
    (reply,) = pucks.handle(bt.get_frame(2, P_ID))
    assert bt.decode_positions(reply.data) == (12345, None)


def test_secondary_encoders_answer_dlc_6() -> None:
    pucks, arm, _ = make(secondary_encoders=True)
    arm.q[0] = 1.0
    (reply,) = pucks.handle(bt.get_frame(1, P_ID))
    assert reply.dlc == 6
    assert bt.decode_positions(reply.data)[1] == round(params.CTS / (2 * np.pi))


def test_packed_torques_need_torque_mode_and_go_through_the_transmission() -> None:
    pucks, arm, clock = make()
    pucks.handle(bt.Frame(0x401, bt.encode_packed_torques([1000, 0, 0, 0])))
    assert arm.tau is None  # safety module idle: the pucks ignore torques
    activate(pucks, clock)
    puck = np.array([1000, 500, -500, 200, 100, -100, 50])
    for f in bt.wam_torque_frames(puck.tolist()):
        pucks.handle(f)
    assert arm.tau is not None
    expected = params.WAM_J2MP.T @ (puck / params.WAM_IPNM)
    assert np.allclose(arm.tau, expected)
    # and back: puck = diag(IPNM) m2jp^T tau
    assert np.allclose(params.WAM_IPNM * (params.WAM_M2JP.T @ arm.tau), puck)


def test_host_cannot_enable_torque_mode_but_can_idle() -> None:
    pucks, _, clock = make()
    pucks.handle(bt.set_frame(1, MODE_ID, 2))
    assert bt.decode_reply(pucks.handle(bt.get_frame(1, MODE_ID))[0].data)[1] == 0
    activate(pucks, clock)
    pucks.handle(bt.set_frame(bt.GROUP_WAM, MODE_ID, 0))
    modes = [bt.decode_reply(f.data)[1] for f in pucks.handle(bt.get_frame(bt.GROUP_WAM, MODE_ID))]
    assert modes == [0] * 7


def test_velocity_fault_idles_the_wam_and_ifault_skips_one() -> None:
    pucks, arm, clock = make()
    activate(pucks, clock)
    pucks.handle(bt.set_frame(10, 55, 1))  # IFAULT
    arm.speed = 1.5  # m/s, VL2 = 1.0 m/s
    pucks.tick()
    assert pucks.fault is None
    pucks.handle(bt.Frame(0x401, bt.encode_packed_torques([0, 0, 0, 0])))
    pucks.tick()
    assert pucks.fault == "velocity fault"
    assert arm.idle[-1] is True
    (pen,) = pucks.handle(bt.get_frame(10, 43))  # PEN: the pendant shows the fault
    pendant = decode_pendant(bt.decode_reply(pen.data, 43)[1])
    assert pendant.faults() == ["velocity"] and pendant.idle_light
    (mode,) = pucks.handle(bt.get_frame(10, MODE_ID))
    assert bt.decode_reply(mode.data)[1] == bt.SafetyMode.IDLE
    clock.t += 0.6
    pucks.tick()  # still too fast half a second later: e-stop
    assert pucks.safety.values[pucks.safety.prop_of(MODE_ID)] == bt.SafetyMode.ESTOP  # type: ignore[index]
    assert not pucks.press_activate()


def test_torque_fault_and_heartbeat_fault() -> None:
    pucks, _, clock = make()
    activate(pucks, clock)
    pucks.handle(bt.Frame(0x402, bt.encode_packed_torques([6000, 0, 0])))
    assert pucks.fault == "torque fault"
    activate(pucks, clock)
    clock.t += 0.2
    pucks.tick()
    assert pucks.fault is None
    clock.t += 0.1  # 0.3 s since the last torque frame: more than the 0.25 s timeout
    pucks.tick()
    assert pucks.fault == "heartbeat fault"


def test_auto_activation_waits_for_the_host_heartbeat() -> None:
    arm, clock = RecordingArm(), Clock()
    pucks = VirtualPucks(arm, arm, PuckSettings(start_awake=True), clock=clock)
    pucks.tick()
    assert pucks.safety.values[pucks.safety.prop_of(MODE_ID)] == 1  # type: ignore[index]
    for _ in range(150):
        clock.t += 0.002
        pucks.handle(bt.Frame(0x401, bt.encode_packed_torques([0, 0, 0, 0])))
        pucks.tick()
    assert pucks.safety.values[pucks.safety.prop_of(MODE_ID)] == 2  # type: ignore[index]


def test_host_may_only_lower_the_safety_mode() -> None:
    pucks, _, _ = make()
    pucks.handle(bt.set_frame(10, MODE_ID, 2))
    assert bt.decode_reply(pucks.handle(bt.get_frame(10, MODE_ID))[0].data)[1] == 1
    pucks.handle(bt.set_frame(10, MODE_ID, 0))
    assert bt.decode_reply(pucks.handle(bt.get_frame(10, MODE_ID))[0].data)[1] == 0
    pucks.reset_estop()
    assert bt.decode_reply(pucks.handle(bt.get_frame(10, MODE_ID))[0].data)[1] == 1


def test_hand_close_runs_until_stalled_then_idles() -> None:
    pucks, arm, clock = make()
    pucks.handle(bt.set_frame(11, CMD_ID, bt.HandCommand.CLOSE))
    assert arm.finger_cmd is not None
    targets, speeds = arm.finger_cmd
    assert targets[0] == pytest.approx(195_000 / params.FINGER_COUNTS_PER_RAD)
    assert speeds[0] > 0 and speeds[1] == 0
    (mode,) = pucks.handle(bt.get_frame(11, MODE_ID))
    assert bt.decode_reply(mode.data)[1] == bt.Mode.TRAPEZOIDAL
    arm.fingers[0] = 0.8  # moving...
    clock.t += 0.02
    pucks.tick()
    assert target(pucks, 0) is not None
    clock.t += 0.06  # ... then blocked for longer than TSTOP (50 ms)
    pucks.tick()
    assert target(pucks, 0) is None
    assert bt.decode_reply(pucks.handle(bt.get_frame(11, MODE_ID))[0].data)[1] == bt.Mode.IDLE
    (p,) = pucks.handle(bt.get_frame(11, P_ID))
    assert bt.decode_positions(p.data)[0] == round(0.8 * params.FINGER_COUNTS_PER_RAD)


def test_hand_move_via_m_and_via_dp_and_cmd_move() -> None:
    pucks, arm, _ = make()
    pucks.handle(bt.set_frame(14, 58, 10_000))  # spread M
    assert arm.finger_cmd is not None
    assert arm.finger_cmd[0][3] == pytest.approx(10_000 / params.SPREAD_COUNTS_PER_RAD)
    arm.fingers[3] = 10_000 / params.SPREAD_COUNTS_PER_RAD
    pucks.tick()
    assert target(pucks, 3) is None
    pucks.handle(bt.set_frame(12, 50, 40_000))  # DP
    pucks.handle(bt.set_frame(12, CMD_ID, bt.HandCommand.MOVE))
    assert arm.finger_cmd[0][1] == pytest.approx(40_000 / params.FINGER_COUNTS_PER_RAD)
    pucks.handle(bt.set_frame(12, MODE_ID, 0))
    assert target(pucks, 1) is None and arm.stops == 2  # spread done, F2 idle


@pytest.mark.parametrize(
    "frame",
    [
        bt.Frame(0x001, b""),
        bt.Frame(0x001, b"\x85\x00"),
        bt.Frame(0x001, bytes([0x85, 0, 2, 0, 0])),
        bt.Frame(0x001, b"\x7f"),  # no property 127
        bt.Frame(0x404, bytes(8)),  # packed torque frame without bit 7
        bt.Frame(0x423, b"\x30"),  # a puck's frame, not the host's
        bt.Frame(0x019, b"\x00"),  # nobody at node 25
    ],
)
def test_malformed_or_foreign_frames_are_ignored(frame: bt.Frame) -> None:
    pucks, _, _ = make()
    assert pucks.handle(frame) == []


def test_idle_arm_drops_the_wam_and_reactivation_waits() -> None:
    arm, clock = RecordingArm(), Clock()
    pucks = VirtualPucks(arm, arm, PuckSettings(start_awake=True), clock=clock)
    activate(pucks, clock)
    pucks.idle_arm("world reset")
    assert pucks.fault == "world reset" and arm.idle[-1] is True
    for _ in range(50):  # 0.1 s of host torque frames: not yet
        clock.t += 0.002
        pucks.handle(bt.Frame(0x401, bt.encode_packed_torques([0, 0, 0, 0])))
        pucks.tick()
    assert pucks.safety.values[pucks.safety.prop_of(MODE_ID)] == 1  # type: ignore[index]
    for _ in range(100):
        clock.t += 0.002
        pucks.handle(bt.Frame(0x401, bt.encode_packed_torques([0, 0, 0, 0])))
        pucks.tick()
    assert pucks.safety.values[pucks.safety.prop_of(MODE_ID)] == 2  # type: ignore[index]


def test_a_control_cycle_is_every_wam_puck_given_its_torque() -> None:
    arm, clock = RecordingArm(), Clock()
    cycles: list[float] = []
    pucks = VirtualPucks(
        arm,
        arm,
        PuckSettings(start_awake=True),
        clock=clock,
        on_cycle=lambda: cycles.append(clock.t),
    )
    low, high = bt.wam_torque_frames([10, 20, 30, 40, 50, 60, 70])
    pucks.handle(bt.get_frame(bt.GROUP_WAM, P_ID))  # a position request is no cycle
    pucks.handle(low)
    assert cycles == []  # pucks 5-7 have no torque yet
    pucks.handle(high)
    assert cycles == [100.0] and pucks.cycles == 1
    pucks.handle(high)
    pucks.handle(high)  # a repeated group does not complete a cycle
    assert pucks.cycles == 1
    clock.t += 0.002
    pucks.handle(low)
    assert cycles == [100.0, 100.002]


def test_wake_up_runs_on_the_boot_clock_not_the_simulated_one() -> None:
    arm, sim, wall = RecordingArm(), Clock(), Clock()
    pucks = VirtualPucks(arm, arm, PuckSettings(), clock=sim, boot_clock=wall)
    pucks.handle(bt.set_frame(1, STAT_ID, bt.Status.READY))
    sim.t += 1.0  # the physics ran on; the firmware is still booting
    assert pucks.handle(bt.get_frame(1, STAT_ID)) == []
    wall.t += 0.1
    (reply,) = pucks.handle(bt.get_frame(1, STAT_ID))
    assert bt.decode_reply(reply.data)[1] == bt.Status.READY
