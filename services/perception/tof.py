"""Time-of-flight depth to points: drop weak returns, range outliers and flying pixels."""

from __future__ import annotations

import numpy as np

from stair_grasp.perception.geometry import drop_depth_edges
from stair_grasp.perception.settings import PerceptionSettings


def filter_tof_depth(
    depth: np.ndarray, amplitude: np.ndarray | None, focal: float, settings: PerceptionSettings
) -> np.ndarray:
    """The depth image with unreliable pixels set to 0.

    Dropped: amplitude below `tof_min_amplitude` (dark or grazing surfaces), depth beyond
    `tof_max_depth`, and flying pixels, found as pixels with a valid neighbour more than
    `tof_veil_angle` nearer or farther (a pixel straddling a depth edge mixes both surfaces).
    """
    z = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    valid = (z > 0) & (z <= settings.tof_max_depth)
    if amplitude is not None:
        valid &= amplitude >= settings.tof_min_amplitude
    angle = np.radians(settings.tof_veil_angle)
    return drop_depth_edges(np.where(valid, z, 0.0), focal, angle, size=3)
