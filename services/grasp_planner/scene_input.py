"""What the planner plans on: a cloud in `base` with, when known, camera views and the table.

`load_scene_file` reads a scene bundle (.npz, conventions.md) or a plain .pcd/.ply cloud;
`from_scene` takes perception's Scene message. `checked` refuses input no plan can come from:
no points, no finite point, or extents and positions no cloud of the robot's table has (one in
millimetres, or in a camera frame). Non-finite rows are dropped (organised clouds carry NaN
where a pixel saw nothing) and counted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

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
    """Read a .npz bundle, a .pcd or a .ply file (metres, in `base`)."""
    p = Path(path)
    if not p.is_file():
        raise SceneInputError(f"{p}: no such file")
    suffix = p.suffix.lower()
    readers = {".npz": _read_npz, ".pcd": _read_pcd, ".ply": _read_ply}
    if suffix not in readers:
        raise SceneInputError(f"{p}: expected a .npz bundle, a .pcd or a .ply file")
    try:
        return readers[suffix](p)
    except SceneInputError:
        raise
    except Exception as exc:  # numpy, plyfile and pypcd4 each raise their own kinds on bad files
        raise SceneInputError(f"{p}: cannot read it: {type(exc).__name__}: {exc}") from None


def _read_npz(path: Path) -> SceneInput:
    with np.load(path, allow_pickle=False) as data:
        if "points" not in data:
            raise SceneInputError(f"{path}: a scene bundle needs a 'points' array")
        points = _xyz(data["points"], path)
        viewpoints = np.asarray(data["viewpoints"], float) if "viewpoints" in data else None
        names = [str(n) for n in data["cameras"]] if "cameras" in data else []
        views = tuple(_view(data, name, path) for name in names)
        plane = np.asarray(data["table_plane"], float) if "table_plane" in data else None
    if viewpoints is not None and (viewpoints.ndim != 2 or viewpoints.shape[1] != 3):
        raise SceneInputError(f"{path}: viewpoints must have shape (K, 3)")
    if plane is not None and plane.shape != (4,):
        raise SceneInputError(f"{path}: table_plane must be (a, b, c, d)")
    return SceneInput(
        points=points,
        viewpoints=np.zeros((0, 3)) if viewpoints is None else viewpoints,
        views=views,
        table_plane=plane,
        source=str(path),
    )


def _view(data: np.lib.npyio.NpzFile, name: str, path: Path) -> CameraView:
    try:
        K = np.asarray(data[f"{name}_K"], float)
        T = np.asarray(data[f"{name}_T_base_cam"], float)
    except KeyError as exc:
        raise SceneInputError(f"{path}: camera {name!r} lacks {exc}") from None
    image = np.asarray(data[f"{name}_image"]) if f"{name}_image" in data else None
    depth = np.asarray(data[f"{name}_depth"], np.float32) if f"{name}_depth" in data else None
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise SceneInputError(f"{path}: camera {name!r}: K must be 3x3 and T_base_cam 4x4")
    if image is not None and (image.dtype != np.uint8 or image.ndim not in (2, 3)):
        raise SceneInputError(f"{path}: camera {name!r}: image must be uint8 (H, W[, 3])")
    if image is not None and depth is not None and image.shape[:2] != depth.shape:
        raise SceneInputError(f"{path}: camera {name!r}: image and depth differ in size")
    return CameraView(name=name, K=K, T_base_cam=T, image=image, depth=depth)


def _read_pcd(path: Path) -> SceneInput:
    from pypcd4.pypcd4 import PointCloud

    cloud = PointCloud.from_path(path)
    missing = {"x", "y", "z"} - set(cloud.fields)
    if missing:
        raise SceneInputError(f"{path}: the PCD has no {sorted(missing)} fields")
    return SceneInput(points=_xyz(cloud.numpy(("x", "y", "z")), path), source=str(path))


def _read_ply(path: Path) -> SceneInput:
    from plyfile import PlyData

    ply = PlyData.read(str(path))
    if "vertex" not in ply:
        raise SceneInputError(f"{path}: the PLY has no vertex element")
    vertex = ply["vertex"].data
    names = vertex.dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise SceneInputError(f"{path}: the PLY's vertices have no x, y, z")
    return SceneInput(
        points=_xyz(np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1), path),
        source=str(path),
    )


def _xyz(array: np.ndarray, path: Path) -> np.ndarray:
    pts = np.asarray(array)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.dtype.kind not in "fiu":
        raise SceneInputError(f"{path}: points must be a numeric (N, 3) array, got {pts.shape}")
    return pts.astype(float)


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
