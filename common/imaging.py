"""Images the services derive from sensor frames, the pinhole projection into them and the
z-buffer of points seen from a camera, computed one way wherever they are needed."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike


def amplitude_image(amplitude: np.ndarray | None, depth: np.ndarray) -> np.ndarray:
    """The 8-bit intensity image of a ToF frame: its amplitude (H, W) with the 99th percentile at
    255, or its depth (H, W) where the frame has no amplitude. Perception publishes this image and
    the 2-D grasp-point classifier is trained on it, so both must compute it here."""
    source = amplitude if amplitude is not None else depth
    top = float(np.percentile(source, 99)) if source.size else 0.0
    if top <= 0:
        return np.zeros(source.shape, np.uint8)
    image: np.ndarray = np.clip(source / top * 255.0, 0, 255).astype(np.uint8)
    return image


def project(
    points: np.ndarray, K: np.ndarray, T_cam_from: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where points (P, 3) fall in a pinhole camera's image of `shape` (H, W): the nearest
    pixel's column u and row v (P,) int, the depth z (P,) along the optical axis, and whether
    each point is in front of the camera and inside the image (P,) bool. T_cam_from (4, 4) maps
    the points' frame into the camera's; u and v are 0 where not inside."""
    cam = points @ T_cam_from[:3, :3].T + T_cam_from[:3, 3]
    z = cam[:, 2]
    front = z > 1e-6
    safe_z = np.where(front, z, 1.0)
    u = np.rint(K[0, 0] * cam[:, 0] / safe_z + K[0, 2])
    v = np.rint(K[1, 1] * cam[:, 1] / safe_z + K[1, 2])
    h, w = shape
    inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    col, row = (np.where(inside, c, 0).astype(np.int64) for c in (u, v))
    return col, row, z, inside


def register_depth(
    points_base: np.ndarray,
    K: np.ndarray,
    T_base_cam: np.ndarray,
    shape: tuple[int, int],
    splat: int = 1,
) -> np.ndarray:
    """Z-buffer depth (H, W) float32 of points seen by a camera; 0 where no point falls.

    Each point covers a (2*splat+1)^2 pixel square, so a sparse cloud still fills the image
    where it has surface; the nearest point wins every pixel.
    """
    h, w = shape
    u, v, z, inside = project(points_base, K, np.linalg.inv(T_base_cam), shape)
    zbuf = np.full(h * w, np.inf)
    np.minimum.at(zbuf, v[inside] * w + u[inside], z[inside])
    window = np.ones((2 * splat + 1,) * 2, np.uint8)
    image: np.ndarray = cv2.erode(zbuf.reshape(h, w).astype(np.float32), window)
    image[~np.isfinite(image)] = 0.0
    return image.astype(np.float32)


def look_at(position: ArrayLike, target: ArrayLike) -> np.ndarray:
    """T_base_cam of an OpenCV camera at `position` looking at `target`, image rows level
    (looking straight down or up, image +x is base +x). ValueError if the two coincide."""
    p, t = np.asarray(position, float), np.asarray(target, float)
    z = t - p
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("a camera cannot look at its own position")
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = p
    return T
