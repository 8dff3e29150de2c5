"""Depth views of a scene that came without depth images, rendered from its own points.

`occlusion.hand_hidden` needs to know what the cameras saw empty. A bare .pcd or .ply cloud, or
a bundle of points and viewpoints, carries no depth image, but what a camera measured of the
surfaces the cloud holds is the cloud's z-buffer seen from where it stood (`rendered_views`).
A cloud that does not say where its cameras stood is seen from where most of its points are
visible (`estimated_viewpoint`). docs/measurements.md (2026-12-24, late morning) compares
them with the real depth images.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from stair_grasp.common.imaging import look_at, project, register_depth
from stair_grasp.grasp_planner.occlusion import SEEN_MARGIN, DepthView

#: The viewpoint search: eyes this far (m) from the cloud's median point, at these elevations
#: (degrees above the horizontal) and every _AZIMUTH_STEP degrees around, then a finer grid
#: about the best of them.
VIEW_DISTANCE = 1.0
_ELEVATIONS = (30.0, 45.0, 60.0, 75.0, 90.0)
_AZIMUTH_STEP = 30.0
#: Points the viewpoint search renders, and at most the views rendered (random subsets of the
#: cloud: a denser cloud than that only makes the pixels finer than its noise).
_SEARCH_POINTS = 10_000
_RENDER_POINTS = 100_000
#: Points sampled to measure a cloud's spacing: a rendered view's pixel is that wide at the
#: cloud's median depth, and a pixel no point fell on takes its nearest neighbour's depth.
_SPACING_SAMPLE = 3000
_NEIGHBOURS = np.ones((3, 3), np.uint8)
#: Longest side of a rendered view (pixels).
_RENDER_MAX_SIDE = 1000


def rendered_views(points: np.ndarray, viewpoints: np.ndarray) -> list[DepthView]:
    """Depth views of the cloud (N, 3) rendered from each viewpoint (K, 3) in `base`, each
    looking at its median point; [] for fewer than two points. See the module's docstring."""
    pts = _subset(np.asarray(points, dtype=float), _RENDER_POINTS)
    if len(pts) < 2:
        return []
    centre = np.median(pts, axis=0)
    spacing = _spacing(pts)
    eyes = np.asarray(viewpoints, dtype=float).reshape(-1, 3)
    views = [_render(pts, eye, centre, spacing) for eye in eyes]
    return [v for v in views if v is not None]


def estimated_viewpoint(points: np.ndarray) -> np.ndarray:
    """Where the cameras that saw the cloud (N >= 2, 3) stood (3,), when it does not say.

    A camera sees every point it measured; from elsewhere, some of them lie behind the surfaces
    of others. Of eyes around the cloud (VIEW_DISTANCE from its median point, above it), the one
    that sees the largest share of a sample of its points unhidden, on a coarse grid of
    directions and then a finer one about the best. On perceived scenes this falls within 9
    degrees of the mean direction of the two real cameras."""
    pts = np.asarray(points, dtype=float)
    sample = _subset(pts, _SEARCH_POINTS)
    centre, spacing = np.median(pts, axis=0), _spacing(sample)

    def eye(elevation: float, azimuth: float) -> np.ndarray:
        e, a = np.radians(elevation), np.radians(azimuth)
        direction = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        out: np.ndarray = centre + VIEW_DISTANCE * direction
        return out

    def visible(direction: tuple[float, float]) -> float:
        """The share of the sample no nearer point of it hides, seen from that direction."""
        cam = _in_camera(sample, eye(*direction), centre)
        cam = cam[cam[:, 2] > spacing]
        if len(cam) == 0:
            return 0.0
        K, shape = _pinhole(cam, spacing)
        u, v, z, _ = project(cam, K, np.eye(4), shape)  # all inside, by _pinhole
        pixel = v * shape[1] + u
        nearest = np.full(shape[0] * shape[1], np.inf)
        np.minimum.at(nearest, pixel, z)
        return float(np.count_nonzero(z < nearest[pixel] + SEEN_MARGIN)) / len(sample)

    around = np.arange(0.0, 360.0, _AZIMUTH_STEP)
    coarse = [(e, a) for e in _ELEVATIONS for a in (around if e < 90.0 else around[:1])]
    best = max(coarse, key=visible)
    de, da = (_ELEVATIONS[1] - _ELEVATIONS[0]) / 2, _AZIMUTH_STEP / 2
    fine = [(min(best[0] + i * de, 90.0), best[1] + j * da) for i in (-1, 0, 1) for j in (-1, 0, 1)]
    return eye(*max(fine, key=visible))


def _subset(points: np.ndarray, n: int) -> np.ndarray:
    """At most n of the points, drawn at random (the same draw for the same cloud)."""
    if len(points) <= n:
        return points
    return points[np.random.default_rng(0).choice(len(points), n, replace=False)]


def _spacing(points: np.ndarray) -> float:
    """The median distance (m) from a sample of the points to their nearest neighbours."""
    sample = _subset(points, _SPACING_SAMPLE)
    distances = cKDTree(points).query(sample, k=2)[0][:, 1]
    return max(float(np.median(distances)), 1e-4)


def _render(
    points: np.ndarray, eye: np.ndarray, centre: np.ndarray, spacing: float
) -> DepthView | None:
    """The z-buffer of the points seen from `eye` looking at `centre`, a pixel `spacing` wide at
    their median depth, holes filled from their neighbours; None if no point is in front."""
    if np.linalg.norm(eye - centre) < 1e-6:
        return None
    cam = _in_camera(points, eye, centre)
    cam = cam[cam[:, 2] > spacing]
    if len(cam) == 0:
        return None
    K, shape = _pinhole(cam, spacing)
    T_base_cam = look_at(eye, centre)
    depth = register_depth(points, K, T_base_cam, shape, splat=0)
    holes = depth == 0
    nearest = cv2.erode(np.where(holes, np.float32(np.inf), depth), _NEIGHBOURS)
    filled = np.where(holes & np.isfinite(nearest), nearest, depth)
    return DepthView(filled, K, np.linalg.inv(T_base_cam))


def _in_camera(points: np.ndarray, eye: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The points (N, 3) in the frame of a camera at `eye` looking at `centre` (look_at)."""
    T = np.linalg.inv(look_at(eye, centre))
    out: np.ndarray = points @ T[:3, :3].T + T[:3, 3]
    return out


def _pinhole(cam: np.ndarray, spacing: float) -> tuple[np.ndarray, tuple[int, int]]:
    """Intrinsics K and image shape (H, W) of a view that holds every point (M, 3, camera
    frame, in front), a pixel `spacing` wide at their median depth (at most _RENDER_MAX_SIDE
    pixels a side)."""
    half = np.abs(cam[:, :2] / cam[:, 2:]).max(axis=0)  # tan of the half-angles (x, y)
    focal = min(float(np.median(cam[:, 2])) / spacing, _RENDER_MAX_SIDE / 2 / half.max())
    w, h = (2 * np.ceil(focal * half)).astype(int) + 3
    return np.array([[focal, 0.0, w / 2], [0.0, focal, h / 2], [0.0, 0.0, 1.0]]), (int(h), int(w))
