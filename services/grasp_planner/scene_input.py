"""What the planner plans on: a cloud in `base` with, when known, camera views and the table.

`load_scene_file` takes a scene file (a .npz bundle of conventions.md, a .pcd or .ply cloud, as
`stair_grasp.common.scene_files` reads them); `from_scene` takes perception's Scene message.
`checked` refuses input no plan can come from: no points, no finite point, or extents and
positions no cloud of the robot's table has (one in millimetres, or in a camera frame).
Non-finite rows are dropped (organised clouds carry NaN where a pixel saw nothing) and counted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stair_grasp.common.scene_files import SceneFileError, read_scene_file
from stair_grasp.grasp_planner.errors import SceneInputError
from stair_grasp.grasp_planner.settings import SceneChecks
from stair_grasp.schemas import CameraView, Scene

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneInput:
    """points (N, 3) float64 in `base`; viewpoints (K, 3); table_plane (a, b, c, d) or None."""

    points: np.ndarray
    viewpoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    views: tuple[CameraView, ...] = ()
    table_plane: np.ndarray | None = None
    source: str = ""
    dropped_nonfinite: int = 0


def from_scene(scene: Scene, source: str = "perception/scene") -> SceneInput:
    """A SceneInput from perception's message."""
    if scene.frame_id != "base":
        raise SceneInputError(f"scene is in frame {scene.frame_id!r}; the planner needs 'base'")
    plane = None if scene.table_plane is None else np.asarray(scene.table_plane, float)
    return SceneInput(
        points=np.asarray(scene.points, dtype=float),
        viewpoints=np.asarray(scene.viewpoints, dtype=float).reshape(-1, 3),
        views=tuple(scene.cameras),
        table_plane=plane,
        source=source,
    )


def load_scene_file(path: str | Path) -> SceneInput:
    """Read a .npz bundle, a .pcd or a .ply file (metres, in `base`; common.scene_files).

    Non-finite points are kept, for `checked` to drop and count.
    """
    try:
        bundle = read_scene_file(path, keep_nonfinite=True)
    except SceneFileError as exc:
        raise SceneInputError(str(exc)) from None
    views = tuple(
        CameraView(name=c.name, K=c.K, T_base_cam=c.T_base_cam, image=c.image, depth=c.depth)
        for c in bundle.cameras
    )
    return SceneInput(
        points=bundle.points.astype(float),
        viewpoints=bundle.viewpoints,
        views=views,
        table_plane=bundle.table_plane,
        source=str(path),
    )


def checked(scene: SceneInput, checks: SceneChecks) -> SceneInput:
    """The scene with non-finite points dropped, or SceneInputError saying why it is unusable."""
    pts = np.asarray(scene.points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SceneInputError(f"points must have shape (N, 3), got {pts.shape}")
    if len(pts) == 0:
        raise SceneInputError("the cloud is empty: nothing to grasp")
    finite = np.all(np.isfinite(pts), axis=1)
    if not finite.any():
        raise SceneInputError(f"none of the cloud's {len(pts)} points is finite (all NaN/inf)")
    dropped = int((~finite).sum())
    if dropped:
        log.info("dropping %d non-finite points of %d", dropped, len(pts))
        pts = pts[finite]
    extent = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if extent > checks.max_extent:
        hint = (
            " (millimetres? the planner takes metres)" if extent > 100 * checks.min_extent else ""
        )
        raise SceneInputError(
            f"the cloud spans {extent:.1f} m, more than a table scene's {checks.max_extent} m{hint}"
        )
    if len(pts) > 1 and extent < checks.min_extent:
        raise SceneInputError(f"the cloud spans only {extent * 1000:.1f} mm: wrong units?")
    median = np.median(pts, axis=0)
    if median[2] > checks.max_median_height:
        raise SceneInputError(
            f"the cloud's median point is {median[2]:.2f} m above the WAM base: is it in a camera "
            "frame (z = depth)? The planner needs points in `base`"
        )
    if float(np.linalg.norm(median)) > checks.max_median_distance:
        raise SceneInputError(
            f"the cloud's median point is {np.linalg.norm(median):.1f} m from the WAM base: "
            "not the robot's scene, or not in `base`"
        )
    plane = scene.table_plane
    if plane is not None and (
        not np.all(np.isfinite(plane)) or abs(np.linalg.norm(plane[:3]) - 1.0) > 1e-3
    ):
        raise SceneInputError("table_plane must be finite with a unit normal")
    return replace(scene, points=pts, dropped_nonfinite=scene.dropped_nonfinite + dropped)
