"""The hand drive: free fingers close coupled; a blocked proximal link lets the distal close on."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from stair_grasp.common.robot import params
from stair_grasp.common.robot.urdf import hand_urdf
from stair_grasp.simulator import hand, physics
from stair_grasp.simulator.errors import CommandError


def _hand_with_obstacle() -> tuple[mujoco.MjModel, mujoco.MjData, hand.HandDrive]:
    """A hand fixed at the origin (palm frame = world), a post in F3's way, 4 cm over the palm."""
    spec = mujoco.MjSpec.from_string(hand_urdf())
    physics.keep_urdf_inertia(spec)
    physics.apply_options(spec)
    spec.option.gravity = [0.0, 0.0, 0.0]
    hand.add_hand_actuators(spec)
    post = spec.worldbody.add_body(name="post", pos=[0.0, 0.095, 0.05])
    physics.set_contact(post.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.01, 0.01]), 0.5)
    model = spec.compile()
    data = mujoco.MjData(model)
    drive = hand.HandDrive(model, data)
    drive.reset(0.0, 0.0)
    return model, data, drive


def _run(model: mujoco.MjModel, data: mujoco.MjData, drive: hand.HandDrive, t: float) -> None:
    for _ in range(round(t / model.opt.timestep)):
        drive.update(model.opt.timestep)
        mujoco.mj_step(model, data)


def _q(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> float:
    return float(data.qpos[model.joint(name).qposadr[0]])


def test_a_stalled_proximal_link_lets_the_distal_close() -> None:
    model, data, drive = _hand_with_obstacle()
    drive.command(np.array([2.0, 2.0, 2.0, 0.0]), np.array([1.5, 1.5, 1.5, 0.0]))
    _run(model, data, drive, 1.6)
    # F1 moved freely: proximal at the target, distal coupled to it.
    assert _q(model, data, "bh_f1_prox") == pytest.approx(2.0, abs=0.02)
    assert _q(model, data, "bh_f1_dist") == pytest.approx(params.DISTAL_COUPLING * 2.0, abs=0.02)
    # F3's proximal link is stopped by the post; the TorqueSwitch broke away, its distal curled on.
    prox3, dist3 = _q(model, data, "bh_f3_prox"), _q(model, data, "bh_f3_dist")
    assert prox3 < 0.8
    assert drive.fingers[2].broken and not drive.fingers[0].broken
    assert dist3 > params.DISTAL_COUPLING * prox3 + 0.3
    # The motor encoder runs on past the blocked link, as a real puck's does.
    assert drive.motor_positions()[2] > prox3 + 0.3


def test_a_stopped_blocked_finger_keeps_squeezing() -> None:
    model, data, drive = _hand_with_obstacle()
    drive.command(np.array([2.0, 2.0, 2.0, 0.0]), np.array([1.5, 1.5, 1.5, 0.0]))
    _run(model, data, drive, 1.6)
    drive.stop()
    _run(model, data, drive, 0.5)
    force = data.actuator_force[model.actuator("bh_f3_prox_act").id]
    assert force > 0.5 * hand.BREAKAWAY_LAG * hand.PROX_KP


def test_opening_re_engages_the_torqueswitch() -> None:
    model, data, drive = _hand_with_obstacle()
    drive.command(np.array([2.0, 2.0, 2.0, 0.0]), np.array([1.5, 1.5, 1.5, 0.0]))
    _run(model, data, drive, 1.6)
    drive.command(np.zeros(4), np.array([2.0, 2.0, 2.0, 0.0]))
    _run(model, data, drive, 1.5)
    assert not any(f.broken for f in drive.fingers)
    assert np.allclose(drive.motor_positions()[:3], 0.0, atol=0.02)


def test_a_stop_brings_a_run_ahead_set_point_back_to_the_finger() -> None:
    model, data, drive = _hand_with_obstacle()
    drive.command(np.array([2.0, 2.0, 2.0, 0.0]), np.array([1.5, 1.5, 1.5, 0.0]))
    _run(model, data, drive, 0.6)
    drive.setpoint[2] = drive.motor_positions()[2] + 1.0  # the motor ran far past a blocked finger
    drive.stop()
    assert drive.setpoint[2] - drive.motor_positions()[2] <= hand.BREAKAWAY_LAG + 1e-9
    before = drive.motor_positions()[2]
    drive.command(np.zeros(4), np.array([2.0, 2.0, 2.0, 0.0]))
    _run(model, data, drive, 0.05)  # within the puck's 50 ms stall time, the finger moves
    assert drive.motor_positions()[2] < before - 0.02


def test_spread_turns_both_fingers() -> None:
    model, data, drive = _hand_with_obstacle()
    drive.command(np.array([0.0, 0.0, 0.0, 1.2]), np.array([0.0, 0.0, 0.0, 2.0]))
    _run(model, data, drive, 1.0)
    assert _q(model, data, "bh_f1_spread") == pytest.approx(1.2, abs=0.02)
    assert _q(model, data, "bh_f2_spread") == pytest.approx(1.2, abs=0.02)


@pytest.mark.parametrize(
    ("targets", "velocities"),
    [(np.zeros(3), np.ones(3)), (np.full(4, np.nan), np.ones(4)), (np.zeros(4), -np.ones(4))],
)
def test_bad_finger_commands_are_typed_errors(targets, velocities) -> None:
    _, _, drive = _hand_with_obstacle()
    with pytest.raises(CommandError):
        drive.command(targets, velocities)
