"""A depth view of a benchmark cloud, so that the planner's occlusion feature has its real input.

A pinhole camera above the table (the simulator's ToF resolution, 176 x 144, aimed by the
`look_at` of common.imaging) sees the cloud; its depth image is the z-buffer of the points,
each covering 3 x 3 pixels as perception fills a camera's holes from the fused cloud (one pixel
per point left half the image's pixels on the objects empty, so most hands read as hidden).
"""

from __future__ import annotations

import numpy as np

from stair_grasp.common.imaging import look_at, register_depth
from stair_grasp.schemas import CameraView

WIDTH, HEIGHT, FOCAL = 176, 144, 220.0


def depth_view(cloud: np.ndarray, eye: np.ndarray, target: np.ndarray) -> CameraView:
    """The view of `cloud` (N, 3) from a camera at `eye` looking at `target` (both in `base`)."""
    T = look_at(tuple(eye), tuple(target))
    K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
    depth = register_depth(np.asarray(cloud, float), K, T, (HEIGHT, WIDTH), splat=1)
    return CameraView(name="tof", K=K, T_base_cam=T, depth=depth)
