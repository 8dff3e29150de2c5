"""Pinhole geometry: depth images to points, rigid transforms, depth edges."""

from __future__ import annotations

import cv2
import numpy as np


def _window(size: int) -> np.ndarray:
    return np.ones((size, size), np.uint8)


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) of the pixels with depth > 0, in row-major pixel order."""
    v, u = np.nonzero(depth > 0)
    return _rays(u, v, depth[v, u].astype(np.float64), K)


def backproject_image(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The organised cloud: camera-frame point (H, W, 3) of every pixel (0 where depth is 0)."""
    pixels = np.indices(depth.shape)
    return _rays(pixels[1], pixels[0], depth.astype(np.float64), K)


def _rays(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    points: np.ndarray = np.stack([x, y, z], axis=-1)
    return points


def transform(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply the 4x4 rigid transform T to points (..., 3)."""
    out: np.ndarray = points @ T[:3, :3].T + T[:3, 3]
    return out


def drop_depth_edges(
    depth: np.ndarray, focal: float, min_angle: float, size: int = 3
) -> np.ndarray:
    """Depth with 0 at "veil" pixels: those with a valid neighbour (in a size x size window)
    so much nearer or farther that the 3-D segment to it lies within `min_angle` (radians) of
    the viewing ray. Real surfaces seen that steeply give no return; such pixels are the flying
    pixels of a ToF camera across a depth edge, or the fattened edges of block matching.
    """
    valid = depth > 0
    radius = size // 2
    # a neighbour r pixels away is r*z/f to the side: a depth step beyond that / tan(min_angle)
    # means a segment steeper than min_angle from the ray
    jump = depth * (radius / focal) / np.tan(min_angle)
    z = depth.astype(np.float32)
    far = cv2.dilate(z, _window(size))  # grey dilation and erosion: the window's max and min
    near = cv2.erode(np.where(valid, z, np.float32(np.inf)), _window(size))
    edge = (far - z > jump) | (z - near > jump)
    return np.where(valid & ~edge, z, 0.0).astype(np.float32)
