"""Training data of the 2-D grasp-point classifier (`grasp_planner.image_points`), from the
simulator: pixels of simulated views labelled by lift tests at their points.

The packaged point_classifier.skops is `image_points.fit(*simulated_training_set(40, 160, 0))`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import mujoco
import numpy as np

from stair_grasp.common.imaging import amplitude_image, look_at
from stair_grasp.grasp_planner.image_points import training_examples
from stair_grasp.schemas import CameraView
from stair_grasp.simulator import lift, scenes, sensors, textures
from stair_grasp.simulator.scenes import Scene
from stair_grasp.simulator.world import World

log = logging.getLogger(__name__)


def simulated_training_set(
    n_scenes: int, per_view: int = 160, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, image_points.N_FEATURES) and lift labels (N,) of pixels of simulated scenes.

    Scenes: single objects, every third one clutter (seeds from `seed`), textured, in the
    simulator's world (the robot in view). View: the mast ToF camera, its amplitude as the 8-bit
    image (as perception makes it). A pixel is good when one of the grasps `_lift_grasps` tries
    at its point lifts an object in the lift tester.
    """
    rng = np.random.default_rng(seed)
    feats, labels = [], []
    for k in range(n_scenes):
        make = scenes.clutter_scene if k % 3 == 2 else scenes.single_object_scene
        X, y = _scene_examples(make(seed + k), per_view, rng, seed + k)
        feats.append(X)
        labels.append(y)
        log.info("scene %d: %d pixels, %.2f lifted", k, len(y), y.mean())
    return np.concatenate(feats), np.concatenate(labels)


def _scene_examples(
    scene: Scene, per_view: int, rng: np.random.Generator, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """One simulator scene's ToF view (textures and sensor noise from `seed`), its pixels
    labelled by lift tests."""
    # The world the service sees: the robot in view, the objects and table textured.
    world = World(scene, prepare=lambda spec, sc: textures.apply_textures(spec, sc, seed))
    mujoco.mj_forward(world.model, world.data)
    pose = look_at(sensors.MAST_TOF_POSITION, sensors.LOOK_AT)
    camera = sensors.ToFCamera(world.model, pose, sensors.ToFSettings(seed=seed))
    try:
        frame, info = camera.capture(world.data), camera.info()
    finally:
        camera.close()
    image = amplitude_image(frame.amplitude, frame.depth)
    view = CameraView(name="tof", K=info.K, T_base_cam=pose, image=image, depth=frame.depth)
    tester = lift.LiftTester(scene)
    top = scene.table.top_z

    def lifted(p: np.ndarray) -> bool:
        grasps = _lift_grasps(p, p - pose[:3, 3])
        return p[2] > top + 0.005 and any(tester.trial(T, 0.0, g).success for T, g in grasps)

    return training_examples([view], lifted, per_view, rng, lambda pts: pts[:, 2] > top + 0.01)


def _lift_grasps(point: np.ndarray, ray: np.ndarray) -> Iterator[tuple[np.ndarray, float]]:
    """The grasps tried at a point, lazily: down with the fingers closing along base x or y,
    and along the camera ray; preshapes 0.35 and 0.8; the point 1, 3 or 5 cm before the palm."""
    down = np.array([0.0, 0.0, -1.0])
    along = ray / np.linalg.norm(ray)
    for z, y_hint in ((down, (1.0, 0.0, 0.0)), (down, (0.0, 1.0, 0.0)), (along, (0.0, 0.0, 1.0))):
        y = np.asarray(y_hint) - np.dot(y_hint, z) * z
        y /= np.linalg.norm(y)
        R = np.stack([np.cross(y, z), y, z], axis=1)
        for standoff in (0.01, 0.03, 0.05):
            for preshape in (0.35, 0.8):
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = R, point - z * standoff
                yield T, preshape
