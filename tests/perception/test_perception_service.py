"""The perception service over real Zenoh: simulator frames in, Scene and PointCloud out, health
naming a sensor that stops, bad frames counted; `capture` writes the scene it receives."""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from helpers import wait_until

from stair_grasp.common import runtime
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.scene_files import read_bundle, write_ply
from stair_grasp.perception import cli
from stair_grasp.perception.recording import read_recording
from stair_grasp.perception.service import PerceptionService
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import (
    CameraInfo,
    DepthImage,
    Health,
    PointCloud,
    Scene,
    StereoImages,
    keys,
)

pytestmark = pytest.mark.integration


class FakeSensors:
    """Publishes the rendered simulator frames again and again, re-stamped, as a driver would."""

    def __init__(self, bus: Bus, frames) -> None:
        self.frames = frames
        self.pubs = {
            "tof": bus.publisher(keys.TOF_DEPTH, DepthImage, large=True),
            "tof_info": bus.publisher(keys.TOF_INFO, CameraInfo),
            "stereo": bus.publisher(keys.STEREO_IMAGES, StereoImages, large=True),
            "stereo_info": bus.publisher(keys.STEREO_INFO, CameraInfo),
        }
        self.send_stereo = True
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        seq = 0
        while not self.stop.wait(0.1):
            seq += 1
            stamp = time.time()
            for name in ("tof", "stereo"):
                if name == "stereo" and (not self.send_stereo or seq % 2):
                    continue
                f = self.frames[name]
                self.pubs[name].put(dataclasses.replace(f.frame, stamp=stamp, seq=seq))
                self.pubs[f"{name}_info"].put(dataclasses.replace(f.info, stamp=stamp))


@pytest.fixture
def running(router: BusConfig, sim) -> Iterator[tuple[BusConfig, PerceptionService, FakeSensors]]:
    settings = PerceptionSettings(sensor_timeout=0.6)
    service = PerceptionService(settings, router)
    service.listen()
    stop = threading.Event()
    runner = threading.Thread(target=service.run, args=(stop,), daemon=True)
    runner.start()
    sensor_bus = Bus("simulator", router)
    sensors = FakeSensors(sensor_bus, sim.frames)
    sensors.thread.start()
    try:
        yield router, service, sensors
    finally:
        sensors.stop.set()
        sensors.thread.join(timeout=2)
        stop.set()
        runner.join(timeout=5)
        service.close()
        sensor_bus.close()


def test_scenes_flow_and_a_stopped_sensor_is_reported(running, sim) -> None:
    config, _, sensors = running
    scenes: list[Scene] = []
    clouds: list[PointCloud] = []
    healths: list[Health] = []
    with Bus("api", config) as client:
        client.subscribe(keys.PERCEPTION_SCENE, Scene, scenes.append)
        client.subscribe(keys.PERCEPTION_CLOUD, PointCloud, clouds.append)
        client.subscribe(keys.health("perception"), Health, healths.append)
        assert wait_until(lambda: any(not s.sensors_missing for s in scenes), 30.0)
        full = next(s for s in scenes if not s.sensors_missing)
        assert {c.name for c in full.cameras} == {"tof", "stereo"}
        assert np.median(sim.surface_distance(full.points)) <= 0.005
        assert full.table_plane is not None and len(full.viewpoints) == 2
        assert wait_until(lambda: bool(clouds), 5.0)
        assert clouds[-1].frame_id == "base" and len(clouds[-1].points) > 1000
        n = len(scenes)
        assert wait_until(lambda: len(scenes) >= n + 5, 10.0)  # at the sensors' rate
        sensors.send_stereo = False
        assert wait_until(lambda: scenes[-1].sensors_missing == ["stereo"], 10.0)
        assert [c.name for c in scenes[-1].cameras] == ["tof"]
        assert wait_until(
            lambda: any(any(m.startswith("stereo: stopped") for m in h.missing) for h in healths),
            5.0,
        )
        assert healths[-1].state == "degraded"


def test_bad_frames_are_counted_and_skipped(running, sim) -> None:
    config, service, sensors = running
    sensors.stop.set()
    sensors.thread.join(timeout=2)
    with Bus("simulator_extra", config) as bus:
        info_pub = bus.publisher(keys.TOF_INFO, CameraInfo)
        depth_pub = bus.publisher(keys.TOF_DEPTH, DepthImage, large=True)
        time.sleep(0.5)
        info_pub.put(sim.frames["tof"].info)
        time.sleep(0.2)
        small = np.ones((10, 10), np.float32)
        depth_pub.put(DepthImage(stamp=time.time(), seq=1, sensor="tof", frame_id="t", depth=small))
        assert wait_until(lambda: service.bus.health.counts().get("bad_frames/tof", 0) >= 1, 5.0)
        snapshot = service.bus.health.snapshot()
        assert any(m.startswith("tof: bad frame") for m in snapshot.missing)


def test_capture_writes_the_next_scene(running, tmp_path, capsys) -> None:
    config, _, _ = running
    port = int(config.endpoint.rsplit(":", 1)[1])
    # the instance as `stair-grasp up` describes it to clients
    runtime.write(
        tmp_path,
        runtime.Runtime(pid=os.getpid(), profile="test", robot=config.robot, bus_port=port),
    )
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    out = tmp_path / "scene.npz"
    args = parser.parse_args(["capture", str(out), "--data-dir", str(tmp_path), "--timeout", "30"])
    code = args.func(args)
    assert code == cli.EXIT_OK, capsys.readouterr().err
    bundle = read_bundle(out)
    assert len(bundle.points) > 1000 and {c.name for c in bundle.cameras} <= {"tof", "stereo"}


def test_the_service_process_serves_a_scene_file(router: BusConfig, tmp_path) -> None:
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(0.3, 1.0, 3000), rng.uniform(-0.5, 0.5, 3000)])
    points = np.column_stack([table, np.full(3000, -0.1)]).astype(np.float32)
    path = write_ply(tmp_path / "mine.ply", points)
    got: list[Scene] = []
    with Bus("api", router) as client:
        client.subscribe(keys.PERCEPTION_SCENE, Scene, got.append)
        proc = subprocess.Popen(
            [sys.executable, "-m", "stair_grasp.perception", "--scene", str(path)],
            env={**os.environ, **router.env()},
        )
        try:
            assert wait_until(lambda: len(got) >= 2, 30.0)
        finally:
            proc.send_signal(signal.SIGTERM)
            code = proc.wait(timeout=10)
    assert code == 0
    np.testing.assert_array_equal(got[-1].points, points)
    assert got[-1].seq > got[0].seq and got[-1].sensors_missing == []
    np.testing.assert_allclose(got[-1].table_plane, [0, 0, 1, 0.1], atol=1e-6)


def test_record_writes_the_frames_it_fuses_for_replay(router: BusConfig, sim, tmp_path) -> None:
    service = PerceptionService(PerceptionSettings(), router, record=tmp_path / "rec")
    try:
        now = time.time()
        for f in sim.frames.values():
            service.feed(dataclasses.replace(f, frame=dataclasses.replace(f.frame, stamp=now)))
        scene = service.step()
        assert scene is not None and scene.sensors_missing == []
        assert service.step() is None  # the same frames again: nothing new to publish
    finally:
        service.close()
    replayed = {f.sensor: f for f in read_recording(tmp_path / "rec")}
    assert set(replayed) == {"tof", "stereo"}
    np.testing.assert_array_equal(replayed["tof"].frame.depth, sim.frames["tof"].frame.depth)
    np.testing.assert_array_equal(replayed["stereo"].frame.left, sim.frames["stereo"].frame.left)
