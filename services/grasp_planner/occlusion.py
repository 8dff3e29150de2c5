"""How much of the open hand lies in space no camera saw empty: the `hand_hidden` feature.

A cloud holds the surfaces the cameras saw, not what lies behind them. A camera with a registered
depth image saw the space in front of each surface it measured as empty: a point is seen empty
when, projected into some such view, it lies nearer than the depth measured at its pixel by more
than SEEN_MARGIN. Any other point is hidden: behind a surface, where a pixel got no return, or
outside every view. In clutter the hidden space holds the parts of the neighbours that no camera
saw, and a hand collision-checked against the cloud alone can press into them.

`hand_hidden` is the share of the corners of the hand's collision boxes, open at the grasp pose
(hand_model.hand_corners), that lie in hidden space.

A scene without depth images (a bare .pcd or .ply cloud, a bundle of points and viewpoints) gets
views rendered from its own points instead (`cloud_views`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stair_grasp.common.imaging import project
from stair_grasp.grasp_planner import hand_model
from stair_grasp.schemas import CameraView

#: How much nearer than the measured surface a point must be to count as seen empty (m): above
#: the cameras' depth noise, so a surface's own points are not seen through.
SEEN_MARGIN = 0.01
OCCLUSION_FEATURE_NAMES: tuple[str, ...] = ("hand_hidden",)


@dataclass(frozen=True)
class DepthView:
    """One camera's depth image (H, W) in metres (0: no return), intrinsics K (3, 3) and the
    transform from `base` into the camera frame, T_cam_base (4, 4)."""

    depth: np.ndarray
    K: np.ndarray
    T_cam_base: np.ndarray

    @classmethod
    def of(cls, view: CameraView) -> DepthView | None:
        """The depth view of a camera view, or None when it has no depth image."""
        if view.depth is None:
            return None
        T = np.linalg.inv(np.asarray(view.T_base_cam, dtype=float))
        return cls(np.asarray(view.depth, dtype=float), np.asarray(view.K, dtype=float), T)


def depth_views(views: Sequence[CameraView]) -> list[DepthView]:
    """The views among `views` that carry a depth image."""
    return [d for d in map(DepthView.of, views) if d is not None]


def seen_empty(points: np.ndarray, views: Sequence[DepthView]) -> np.ndarray:
    """Whether each point (P, 3) in `base` lies in front of a surface some view measured (P,)."""
    seen = np.zeros(len(points), dtype=bool)
    for view in views:
        u, v, z, inside = project(points, view.K, view.T_cam_base, view.depth.shape)
        measured = np.where(inside, view.depth[v, u], 0.0)
        seen |= inside & (measured > 0.0) & (z < measured - SEEN_MARGIN)
    return seen


def hand_hidden(
    palm_poses: np.ndarray, spreads: np.ndarray, preshapes: np.ndarray, views: Sequence[DepthView]
) -> np.ndarray:
    """The share (M,) of each open hand's box corners at its palm pose (M, 4, 4) in `base` that
    no view saw empty; 0 for all when there are no views."""
    m = len(palm_poses)
    if not views or m == 0:
        return np.zeros(m)
    hands, hand_of = np.unique(np.stack([spreads, preshapes], 1), axis=0, return_inverse=True)
    hand_of = hand_of.reshape(-1)
    out = np.empty(m)
    for k, (spread, preshape) in enumerate(hands):
        sel = np.flatnonzero(hand_of == k)
        corners = hand_model.hand_corners(float(spread), float(preshape))
        R, t = palm_poses[sel, :3, :3], palm_poses[sel, :3, 3]
        world = np.einsum("mij,cj->mci", R, corners) + t[:, None, :]
        seen = seen_empty(world.reshape(-1, 3), views).reshape(len(sel), len(corners))
        out[sel] = 1.0 - seen.mean(axis=1)
    return out
