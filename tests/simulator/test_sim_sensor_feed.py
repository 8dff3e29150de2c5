"""The sensor feed: both cameras rendered on the bus, the ones due together with one stamp."""

from __future__ import annotations

import threading
import time

import pytest

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.schemas import DepthImage, StereoImages, keys
from stair_grasp.simulator import scenes
from stair_grasp.simulator.sensor_feed import SensorFeed, next_trigger
from stair_grasp.simulator.textures import apply_textures
from stair_grasp.simulator.world import World


@pytest.mark.integration
def test_frames_due_together_share_a_stamp(bus_config: BusConfig) -> None:
    world = World(scenes.single_object_scene(2), prepare=apply_textures)
    stamps: dict[str, list[float]] = {"tof": [], "stereo": []}
    lock = threading.Lock()

    def seen(sensor: str, stamp: float) -> None:
        with lock:
            stamps[sensor].append(stamp)

    with Bus("probe", bus_config) as probe, Bus("simulator", bus_config) as sim:
        probe.subscribe(keys.TOF_DEPTH, DepthImage, lambda m: seen("tof", m.stamp))
        probe.subscribe(keys.STEREO_IMAGES, StereoImages, lambda m: seen("stereo", m.stamp))
        time.sleep(0.3)  # the subscriptions reach the router
        feed = SensorFeed(world, sim, tof_hz=10.0, stereo_hz=5.0).start()
        try:
            deadline = time.monotonic() + 20.0
            while len(stamps["stereo"]) < 3 and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            feed.stop()
    with lock:
        tof, stereo = list(stamps["tof"]), list(stamps["stereo"])
    assert len(stereo) >= 3 and len(tof) >= len(stereo), (tof, stereo)
    assert set(stereo) <= set(tof)  # every stereo pair was triggered with a ToF frame


def test_a_late_camera_keeps_its_phase_and_fires_with_the_others() -> None:
    epoch = 100.0
    assert next_trigger(epoch, 0.5, 100.0) == 100.5
    assert next_trigger(epoch, 0.5, 101.3) == 101.5  # late by 0.3 s: back on its lattice
    late_tof, stereo = next_trigger(epoch, 0.5, 101.6), next_trigger(epoch, 1.0, 101.0)
    assert late_tof == stereo == 102.0  # they meet again
