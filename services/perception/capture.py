"""Scenes as bundles: the current scene from the bus, or a recorded directory perceived offline."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.health import HealthCounters
from stair_grasp.perception.bundle import Bundle, BundleCamera
from stair_grasp.perception.errors import PerceptionError
from stair_grasp.perception.inputs import FrameStore
from stair_grasp.perception.pipeline import Pipeline
from stair_grasp.perception.recording import read_recording
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import Scene, keys


class CaptureError(PerceptionError):
    """No scene to capture."""


def scene_to_bundle(scene: Scene) -> Bundle:
    """The bundle (conventions.md) of a Scene."""
    cameras = tuple(
        BundleCamera(c.name, c.K, c.T_base_cam, c.image, c.depth) for c in scene.cameras
    )
    return Bundle(np.asarray(scene.points, np.float32), np.asarray(scene.viewpoints), cameras)


def capture_scene(bus_config: BusConfig, timeout: float) -> Scene:
    """The next Scene perception publishes (waits up to `timeout` seconds)."""
    got: list[Scene] = []
    done = threading.Event()

    def on_scene(scene: Scene) -> None:
        if not done.is_set():
            got.append(scene)
            done.set()

    with Bus("cli_capture", bus_config) as bus:
        bus.subscribe(keys.PERCEPTION_SCENE, Scene, on_scene, queue_size=1)
        if not done.wait(timeout):
            raise CaptureError(
                f"no scene on {bus.key(keys.PERCEPTION_SCENE)} within {timeout:.0f} s "
                "(is perception running and are the sensors publishing?)"
            )
    return got[0]


def perceive_recording(directory: str | Path, settings: PerceptionSettings) -> Scene:
    """The scene of the last aligned frames of a recorded directory, computed offline."""
    store = FrameStore(settings, HealthCounters("perception"))
    last = None
    for f in read_recording(directory):
        store.put_info(f.sensor, f.info, now=f.frame.stamp)
        store.put_frame(f.sensor, f.frame, now=f.frame.stamp)
        last = f.frame.stamp
    assert last is not None  # read_recording raises on an empty directory
    frames, missing = store.take(now=last)
    if not frames:
        raise CaptureError(f"{directory}: no usable frames ({missing})")
    scene, _ = Pipeline(settings).run(frames, list(missing))
    return scene
