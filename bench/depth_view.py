"""A depth view of a benchmark cloud, so that the planner's occlusion feature has its real input.

The cloud's points are projected into a pinhole camera above the table (the simulator's ToF
resolution, 176 x 144) and the nearest depth per pixel kept: a z-buffer of the cloud.
"""

from __future__ import annotations

import numpy as np

from stair_grasp.schemas import CameraView

WIDTH, HEIGHT, FOCAL = 176, 144, 220.0


def depth_view(cloud: np.ndarray, eye: np.ndarray, target: np.ndarray) -> CameraView:
    """The view of `cloud` (N, 3) from a camera at `eye` looking at `target` (both in `base`)."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([right, down, forward])
    T[:3, 3] = eye
    K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
    cam = (np.asarray(cloud, float) - eye) @ T[:3, :3]
    z = cam[:, 2]
    u = np.rint(FOCAL * cam[:, 0] / z + WIDTH / 2).astype(int)
    v = np.rint(FOCAL * cam[:, 1] / z + HEIGHT / 2).astype(int)
    ok = (z > 0) & (u >= 0) & (u < WIDTH) & (v >= 0) & (v < HEIGHT)
    depth = np.full(HEIGHT * WIDTH, np.inf)
    np.minimum.at(depth, v[ok] * WIDTH + u[ok], z[ok])
    depth[np.isinf(depth)] = 0.0
    image = depth.reshape(HEIGHT, WIDTH).astype(np.float32)
    return CameraView(name="tof", K=K, T_base_cam=T, depth=image)
