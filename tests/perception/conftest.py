"""A simulated table scene seen by STAIR's cameras, rendered once for the perception tests.

A plain bowl (no texture: stereo cannot match it), a textured block and a textured box on the
plain table; frames from the simulator's default rig; the true surfaces from dense ray casts.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from stair_grasp.perception.inputs import SensorFrame
from stair_grasp.simulator import physics, scenes, sensors, textures
from stair_grasp.simulator.objects import make_object
from stair_grasp.simulator.scenes import PlacedObject, Scene

LAYOUT = (("bowl", 0.52, 0.13), ("block", 0.60, -0.12), ("box", 0.70, 0.08))


@dataclass
class SimScene:
    model: mujoco.MjModel
    data: mujoco.MjData
    rig: sensors.SensorRig
    frames: dict[str, SensorFrame]
    truth: cKDTree  # dense samples of the visible true surfaces
    geom_names: list[str]

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        return self.truth.query(points)[0]

    def pixel_truth(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """True z-depth and geom id (-1: nothing) of every pixel of a camera, by ray casting."""
        i = self.frames[camera].info
        return ray_cast_image(self.model, self.data, i.K, i.T_base_cam, i.height, i.width)

    def geom_ids(self, body: str) -> list[int]:
        return [i for i, n in enumerate(self.geom_names) if n.startswith(f"{body}_g")]


def ray_cast_image(
    model: mujoco.MjModel, data: mujoco.MjData, K: np.ndarray, T: np.ndarray, h: int, w: int
) -> tuple[np.ndarray, np.ndarray]:
    """Z-depth (0: no hit) and geom ids of each pixel's ray from a pinhole camera at T."""
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)
    rays = rays.reshape(-1, 3)
    norm = np.linalg.norm(rays, axis=1)
    dirs = (T[:3, :3] @ (rays / norm[:, None]).T).T
    geom = np.zeros(len(dirs), np.int32)
    dist = np.zeros(len(dirs))
    origin = T[:3, 3].astype(float).copy()
    n = len(dirs)
    mujoco.mj_multiRay(model, data, origin, dirs.ravel(), None, 1, -1, geom, dist, None, n, 10.0)
    depth = np.where(dist > 0, dist / norm, 0.0)
    return depth.reshape(h, w), np.where(dist > 0, geom, -1).reshape(h, w)


def make_scene() -> Scene:
    placed = []
    for cls, x, y in LAYOUT:
        obj = make_object(cls, np.random.default_rng(7), name=f"{cls}_0")
        R = Rotation.from_quat(obj.rest_quat)
        z = physics.TABLE_TOP_Z + 0.001 - float(obj.bounds(R.as_matrix())[0, 2])
        placed.append(PlacedObject(obj, (x, y, z), tuple(float(q) for q in R.as_quat())))
    return scenes.settle_scene(Scene(tuple(placed), seed=7, kind="test"))


def _truth(model: mujoco.MjModel, data: mujoco.MjData, poses: list[np.ndarray]) -> cKDTree:
    """Dense samples (~2 mm apart) of the surfaces seen from `poses` (a virtual 800x600 camera
    at each)."""
    K = np.array([[560.0, 0.0, 399.5], [0.0, 560.0, 299.5], [0.0, 0.0, 1.0]])
    samples = []
    for T in poses:
        depth, _ = ray_cast_image(model, data, K, T, 600, 800)
        v, u = np.nonzero(depth > 0)
        z = depth[v, u]
        cam = np.column_stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
        samples.append(cam @ T[:3, :3].T + T[:3, 3])
    return cKDTree(np.concatenate(samples))


@pytest.fixture(scope="session")
def sim() -> SimScene:
    scene = make_scene()
    spec = scenes.build_spec(scene)
    textures.apply_textures(spec, scene)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = sensors.default_rig(model)
    tof = rig.tof.capture(data, stamp=100.0)
    stereo = rig.stereo.capture(data, stamp=100.02)
    frames = {
        "tof": SensorFrame("tof", rig.tof.info(100.0), tof),
        "stereo": SensorFrame("stereo", rig.stereo.info(100.02), stereo),
    }
    truth = _truth(model, data, [rig.tof.T_base_cam, rig.stereo.T_base_cam])
    names = [model.geom(i).name for i in range(model.ngeom)]
    return SimScene(model, data, rig, frames, truth, names)
