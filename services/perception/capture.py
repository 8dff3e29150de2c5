"""Scenes and bundles both ways: the current scene from the bus, a recorded directory perceived
offline, and a user's scene file (.npz, .pcd, .ply) as a Scene to publish."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.health import HealthCounters
from stair_grasp.common.scene_files import Bundle, BundleCamera
from stair_grasp.common.table_plane import NoPlaneError, fit_table_plane
from stair_grasp.perception.errors import PerceptionError
from stair_grasp.perception.inputs import FrameStore
from stair_grasp.perception.pipeline import Pipeline
from stair_grasp.perception.recording import read_recording
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import CameraView, Scene, keys


class CaptureError(PerceptionError):
    """No scene to capture."""


def scene_to_bundle(scene: Scene) -> Bundle:
    """The bundle (conventions.md) of a Scene."""
    cameras = tuple(
        BundleCamera(c.name, c.K, c.T_base_cam, c.image, c.depth) for c in scene.cameras
    )
    return Bundle(np.asarray(scene.points, np.float32), np.asarray(scene.viewpoints), cameras)


def bundle_to_scene(
    bundle: Bundle, settings: PerceptionSettings, stamp: float, seq: int = 0
) -> Scene:
    """A Scene of a bundle or plain cloud as given (no crop), with its table plane fitted."""
    try:
        s = settings
        plane, _ = fit_table_plane(
            bundle.points.astype(np.float64), s.plane_threshold, s.plane_trials, s.plane_sample
        )
    except NoPlaneError:
        plane = None
    cameras = [
        CameraView(name=c.name, K=c.K, T_base_cam=c.T_base_cam, image=c.image, depth=c.depth)
        for c in bundle.cameras
    ]
    return Scene(
        stamp=stamp,
        seq=seq,
        points=bundle.points,
        viewpoints=bundle.viewpoints,
        table_plane=plane,
        cameras=cameras,
    )


def capture_scene(bus_config: BusConfig, timeout: float) -> Scene:
    """The next Scene perception publishes (waits up to `timeout` seconds)."""
    got: list[Scene] = []
    done = threading.Event()

    def on_scene(scene: Scene) -> None:
        if not done.is_set():
            got.append(scene)
            done.set()

    with Bus("cli_capture", bus_config) as bus:
        bus.subscribe(keys.PERCEPTION_SCENE, Scene, on_scene, latest=True)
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
