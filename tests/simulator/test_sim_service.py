"""The simulator service: scenes by name, ground truth, reset; the real process on a real bus."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import free_port

from stair_grasp.common import barrett as bt
from stair_grasp.common.barrett_properties import Prop
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.robot import params
from stair_grasp.schemas import DepthImage, StereoImages, keys
from stair_grasp.schemas.simulator import GroundTruthRequest, ObjectPoses, SimReset, SimStatus
from stair_grasp.simulator import physics, scenes, service
from stair_grasp.simulator.errors import SimulatorError


def test_make_scene_by_name(tmp_path: Path) -> None:
    assert service.make_scene("single", 3) == scenes.single_object_scene(3)
    assert len(service.make_scene("clutter", 3).objects) > 5
    assert service.make_scene("empty").objects == ()
    path = tmp_path / "s.json"
    scenes.save_scene(scenes.single_object_scene(4), path)
    assert service.make_scene("file", scene_file=str(path)) == scenes.single_object_scene(4)
    with pytest.raises(SimulatorError):
        service.make_scene("stack")


def test_settings_come_from_the_environment_with_clear_errors() -> None:
    env = {
        "STAIR_SIM_SEED": "7",
        "STAIR_SIM_TOF_HZ": "3.5",
        "STAIR_SIM_REALTIME_FACTOR": "2",
        "STAIR_SIM_CLASSES": "mug, can",
        "STAIR_SIM_CAN_SCHEDULING": "nice:5",
    }
    s = service.SimSettings.from_env(env)
    assert (s.seed, s.tof_hz, s.realtime_factor) == (7, 3.5, 2.0)
    assert s.classes == ("mug", "can") and s.can_scheduling == "nice:5"
    assert service.SimSettings.from_env({}) == service.SimSettings()
    with pytest.raises(SimulatorError, match="STAIR_SIM_SEED='x'"):
        service.SimSettings.from_env({"STAIR_SIM_SEED": "x"})


def test_ground_truth_and_reset_without_the_bus() -> None:
    svc = service.SimulatorService(service.SimSettings(scene="single", seed=2, can_port=0))
    truth = service.ground_truth(svc.world)
    assert truth.table_height == physics.TABLE_TOP_Z
    (obj,) = truth.objects
    assert np.all(obj.size > 0.0) and obj.pose.position[2] > physics.TABLE_TOP_Z
    status = svc.reset(SimReset(kind="clutter", seed=1))
    assert status.ok and len(status.objects) > 5
    assert {o.name for o in service.ground_truth(svc.world).objects} == set(status.objects)
    bad = svc.reset(SimReset(kind="file", scene_file="/nonexistent.json"))
    assert not bad.ok and "cannot read" in bad.reason
    assert len(service.ground_truth(svc.world).objects) == len(status.objects)  # unchanged


def test_host_cycles_clock_the_world_and_reset_releases_an_estop() -> None:
    settings = service.SimSettings(scene="empty", can_port=0, lockstep="period")
    svc = service.SimulatorService(settings)
    pucks, world = svc.pucks, svc.world
    safety = params.SAFETY_MODULE_ID
    pucks.handle(bt.set_frame(safety, 5, int(bt.Status.READY)))  # wake-up: wall time
    time.sleep(pucks.settings.wake_time + 0.01)
    pucks.tick()
    assert pucks.safety.awake

    def cycles(n: int) -> None:  # driver cycles: GET P, then both packed-torque groups
        for _ in range(n):
            pucks.handle(bt.get_frame(bt.GROUP_WAM, 48))
            for frame in bt.wam_torque_frames([0] * 7):
                pucks.handle(frame)
        pucks.tick()

    t0 = world.time
    cycles(90)  # 0.18 s simulated, however long it took: the operator has not activated yet
    assert world.time == pytest.approx(t0 + 90 * svc.settings.control_period)
    assert pucks.clock() == world.clock()
    assert pucks.safety.values[Prop.MODE] == bt.SafetyMode.IDLE
    cycles(15)  # past auto_activate_after (0.2 s) of torque frames, in simulated time
    assert pucks.safety.values[Prop.MODE] == bt.SafetyMode.ACTIVE
    pucks.handle(bt.set_frame(safety, 8, int(bt.SafetyMode.ESTOP)))
    assert pucks.safety.values[Prop.MODE] == bt.SafetyMode.ESTOP
    assert svc.reset(SimReset(kind="empty")).ok
    assert pucks.safety.values[Prop.MODE] == bt.SafetyMode.IDLE


def _count(frames: dict[str, int], name: str, msg: DepthImage | StereoImages) -> None:
    frames[name] += 1


@pytest.mark.integration
def test_the_simulator_process_serves_the_bus_and_can(router: BusConfig) -> None:
    can_port = free_port()
    cmd = [
        sys.executable,
        "-m",
        "stair_grasp.simulator.service",
        "--scene",
        "single",
        "--seed",
        "5",
        "--can-port",
        str(can_port),
    ]
    proc = subprocess.Popen(cmd, env={**os.environ, **router.env()})
    try:
        with Bus("api", router) as bus:
            frames: dict[str, int] = {"tof": 0, "stereo": 0}
            bus.subscribe(keys.TOF_DEPTH, DepthImage, lambda m: _count(frames, "tof", m))
            bus.subscribe(keys.STEREO_IMAGES, StereoImages, lambda m: _count(frames, "stereo", m))
            assert not bus.wait_for({"simulator"}, timeout=20.0)
            truth = bus.request(keys.SIM_GROUND_TRUTH, GroundTruthRequest(), ObjectPoses)
            assert len(truth.objects) == 1
            status = bus.request(keys.SIM_RESET, SimReset(kind="clutter", seed=2), SimStatus)
            assert status.ok and len(status.objects) > 5
            frames.update(tof=0, stereo=0)
            truth = bus.request(keys.SIM_GROUND_TRUTH, GroundTruthRequest(), ObjectPoses)
            assert {o.name for o in truth.objects} == set(status.objects)
            deadline = time.monotonic() + 20.0
            while min(frames.values()) < 2 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert min(frames.values()) >= 2, frames  # cameras keep publishing across the reset
        with socket.create_connection(("127.0.0.1", can_port), timeout=5.0) as sock:
            assert sock.recv(64).startswith(b"< hi >")
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0
