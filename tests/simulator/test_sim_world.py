"""The World: the pucks' physics interface on the WAM + hand model, brakes, ground truth, reset."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from stair_grasp.common.robot import params
from stair_grasp.common.robot.model import gravity_torques
from stair_grasp.simulator import pucks, pucks_hand, scenes
from stair_grasp.simulator.errors import CommandError, ModelError
from stair_grasp.simulator.world import MAX_BURST, PUCK_JOINT_TORQUE_LIMITS, World, WorldSettings


@pytest.fixture
def world() -> World:
    return World(scenes.single_object_scene(4))


def _protocol_methods(proto: type) -> set[str]:
    return {n for n in vars(proto) if not n.startswith("_")}


def test_world_implements_the_pucks_protocols() -> None:
    for proto in (pucks.JointIO, pucks_hand.HandIO):
        for name in _protocol_methods(proto):
            assert callable(getattr(World, name, None)), name


def test_gravity_compensation_from_pinocchio_holds_the_arm(world: World) -> None:
    """The same URDF in Pinocchio and MuJoCo: RNEA gravity torques keep the arm still."""
    world.reset_state(params.WAM_READY)
    for _ in range(250):
        world.set_joint_torques(gravity_torques(world.joint_positions()))
        world.step()
    assert np.abs(world.joint_positions() - params.WAM_READY).max() < 0.01
    assert world.monitored_speed() < 0.01


def test_without_torques_the_arm_falls_and_the_brakes_slow_it(world: World) -> None:
    world.reset_state(params.WAM_READY)
    world.set_idle(braked=False)
    world.step(150)
    free = np.abs(world.joint_positions() - params.WAM_READY).max()
    assert world.monitored_speed() > 0.05
    world.reset_state(params.WAM_READY)
    world.set_idle(braked=True)
    world.step(150)
    braked = np.abs(world.joint_positions() - params.WAM_READY).max()
    assert free > 0.1 and braked < free / 5


def test_torques_are_clipped_where_the_pucks_saturate(world: World) -> None:
    # Saturated pucks (each ±PUCK_TORQUE_MAX, signed to add up) give each joint its limit.
    puck = np.sign(params.WAM_J2MP) * params.PUCK_TORQUE_MAX
    for j in range(params.N_JOINTS):
        joint = params.WAM_J2MP.T @ (puck[:, j] / params.WAM_IPNM)
        assert joint[j] == pytest.approx(PUCK_JOINT_TORQUE_LIMITS[j])
    # Above the controller's limits (J2 needs about as much as its limit against gravity alone)
    # torques reach the joints; beyond the pucks' they are clipped, by the motors and the joints.
    for tau, expected in [
        (1.5 * params.WAM_TORQUE_LIMITS, 1.5 * params.WAM_TORQUE_LIMITS),
        (np.full(7, 1e3), PUCK_JOINT_TORQUE_LIMITS),
    ]:
        world.reset_state(params.WAM_READY)
        world.set_joint_torques(tau)
        world.step()
        assert np.allclose(world.data.actuator_force[world._arm_act], expected)
        assert np.allclose(world.data.qfrc_actuator[world._arm_dadr], expected)


def test_fingers_follow_commands_and_stop(world: World) -> None:
    world.reset_state(params.WAM_READY)
    target = np.array([1.0, 1.0, 1.0, 0.8])
    world.command_fingers(target, np.array([1.2, 1.2, 1.2, 2.0]))
    for _ in range(100):
        world.set_joint_torques(gravity_torques(world.joint_positions()))
        world.step(10)
    assert np.allclose(world.finger_positions(), target, atol=0.03)
    world.command_fingers(np.zeros(4), np.array([1.2, 1.2, 1.2, 2.0]))
    world.step(50)
    world.stop_fingers()
    world.step(100)  # each finger settles on its set-point, then stays there
    held = world.finger_positions()
    assert np.all(held[:3] > 0.5)
    world.step(100)
    assert np.allclose(world.finger_positions(), held, atol=0.005)


def test_ground_truth_and_reset(world: World) -> None:
    scene = world.scene
    world.reset_state()
    poses = world.object_poses()
    assert set(poses) == {p.obj.name for p in scene.objects}
    (p,) = scene.objects
    assert np.allclose(poses[p.obj.name][0], p.position)
    clutter = scenes.clutter_scene(1)
    world.reset(clutter)
    assert set(world.object_poses()) == {o.obj.name for o in clutter.objects}
    assert world.time == 0.0 and np.allclose(world.joint_positions(), params.WAM_HOME)


def test_bad_commands_are_typed_errors(world: World) -> None:
    with pytest.raises(CommandError):
        world.set_joint_torques(np.zeros(6))
    with pytest.raises(CommandError):
        world.set_joint_torques(np.full(7, np.inf))
    with pytest.raises(CommandError):
        world.reset_state(np.zeros(3))


def test_prepare_hook_runs_on_every_build_and_keeps_materials() -> None:
    seen: list[int] = []

    def prepare(spec, scene) -> None:  # type: ignore[no-untyped-def]
        seen.append(len(scene.objects))
        spec.add_material(name="paint", rgba=[1.0, 0.0, 0.0, 1.0])
        spec.geoms[-1].material = "paint"

    world = World(scenes.single_object_scene(1), prepare=prepare)
    world.reset(scenes.clutter_scene(1))
    assert seen == [1, len(world.scene.objects)]
    assert world.model.nmat == 1


def test_a_control_cycle_steps_one_period_and_holds_off_real_time() -> None:
    settings = WorldSettings(lockstep="period", control_period=0.004, lockstep_idle=0.2)
    world = World(settings=settings)
    assert not world.lockstepped
    t0 = world.time
    world.control_cycle()
    assert world.time == pytest.approx(t0 + 0.004) and world.cycles == 1
    assert world.lockstepped
    stop = threading.Event()
    physics = threading.Thread(target=world.run_realtime, args=(stop,))
    physics.start()
    try:
        for _ in range(10):  # a slow host: 10 cycles in 0.1 s of wall time
            world.control_cycle()
            time.sleep(0.01)
        assert world.time == pytest.approx(t0 + 11 * 0.004)  # nothing stepped in between
        time.sleep(0.6)  # no host: real time resumes 0.2 s later, from there, not catching up
        assert not world.lockstepped
        assert 0.1 < world.time - (t0 + 11 * 0.004) < 0.45
    finally:
        stop.set()
        physics.join()


def test_a_stalled_host_stops_the_world_while_it_commands_torques() -> None:
    settings = WorldSettings(lockstep_idle=0.02, lockstep_torque_idle=0.3)
    world = World(settings=settings)
    world.reset_state(params.WAM_READY)
    world.control_cycle()
    time.sleep(0.05)
    assert not world.lockstepped  # braked: real time resumes at once, objects settle
    world.set_joint_torques(gravity_torques(world.joint_positions()))
    world.control_cycle()
    time.sleep(0.05)
    assert world.lockstepped  # a late cycle under torque control: the world waits for it
    time.sleep(0.3)
    assert not world.lockstepped  # the host is gone
    world.control_cycle()
    world.set_idle(braked=True)
    time.sleep(0.05)
    assert not world.lockstepped


def test_elapsed_cycles_step_the_hosts_time_at_most_a_burst_each() -> None:
    world = World(settings=WorldSettings(lockstep="elapsed", lockstep_idle=0.5))
    world.control_cycle()  # the first cycle: one period
    assert world.time == pytest.approx(0.002)
    t0, wall0 = world.time, time.monotonic()
    for _ in range(10):
        time.sleep(0.005)  # 2.5 steps per cycle (more when the machine is loaded)
        world.control_cycle()
    wall = time.monotonic() - wall0
    stepped = world.time - t0  # in steps of 2 ms, less than one carried over, any excess skipped
    assert wall - 0.005 < stepped + world.skipped <= wall + 0.001
    t0, skipped = world.time, world.skipped
    time.sleep(0.1)  # a late host: one cycle steps at most MAX_BURST steps, the rest is lost
    world.control_cycle()
    assert world.time - t0 == pytest.approx(MAX_BURST * 0.002)
    assert world.skipped - skipped > 0.08


def test_lockstep_off_and_bad_settings() -> None:
    world = World(settings=WorldSettings(lockstep="off"))
    world.control_cycle()
    assert world.time == 0.0 and not world.lockstepped
    with pytest.raises(ModelError):
        World(settings=WorldSettings(control_period=0.003))
    with pytest.raises(ModelError):
        World(settings=WorldSettings(lockstep="sometimes"))


def test_the_clock_runs_on_across_resets(world: World) -> None:
    world.step(50)
    world.reset_state()
    assert world.time == 0.0 and world.clock() == pytest.approx(0.1)
    world.step(25)
    world.reset(scenes.single_object_scene(5))
    assert world.clock() == pytest.approx(0.15)
