"""Scene files: bundles (.npz, the format of conventions.md) and plain point clouds (.pcd, .ply).

The one reader and writer of these formats, for perception (capture, `--scene`) and the planner's
offline `plan` alike. It depends only on numpy, plyfile and pypcd4 (those two load when a .ply or
.pcd is read or written).

A bundle holds `points` (N, 3) float32 in `base` (required), `viewpoints` (K, 3) float64,
`cameras` (C,) str and per camera `<cam>_K`, `<cam>_T_base_cam`, `<cam>_image`, `<cam>_depth`;
beyond conventions.md, an optional `table_plane` (a, b, c, d) float64, which the planner takes
when a bundle has one. A .pcd or .ply file means `points` alone. Nothing is ever unpickled.

Non-finite points: a .pcd's (an organised cloud's holes) are dropped; in a bundle or a .ply they
are an error, unless the reader is asked to keep them (`keep_nonfinite=True`, for a caller that
drops and counts them itself).
"""

from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

POINT_SUFFIXES = (".npz", ".pcd", ".ply")
_CAMERA_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]*$")


class SceneFileError(ValueError):
    """A file that is not a valid bundle or point cloud, or a bundle that cannot be written."""


@dataclass(frozen=True)
class BundleCamera:
    """One camera of a bundle: intrinsics, pose in `base`, image and depth registered to it."""

    name: str
    K: np.ndarray
    T_base_cam: np.ndarray
    image: np.ndarray | None = None
    depth: np.ndarray | None = None


@dataclass(frozen=True)
class Bundle:
    """A scene as offline planning takes it."""

    points: np.ndarray
    viewpoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cameras: tuple[BundleCamera, ...] = ()
    table_plane: np.ndarray | None = None


def _numbers(value: object, shape: tuple[int | None, ...], what: str, where: str) -> np.ndarray:
    """`value` as an array of numbers of `shape` (None: any length), finite; else SceneFileError."""
    arr = np.asarray(value)
    dims = ", ".join("N" if n is None else str(n) for n in shape)
    if (
        arr.dtype.kind not in "fiu"
        or arr.ndim != len(shape)
        or any(n is not None and n != s for n, s in zip(shape, arr.shape, strict=True))
    ):
        got = f"{arr.shape} {arr.dtype}"
        raise SceneFileError(f"{where}: {what} must be ({dims}) numbers, got {got}")
    if not np.all(np.isfinite(arr)):
        raise SceneFileError(f"{where}: {what}: NaN or infinity")
    return arr


def _points(value: object, where: str, keep_nonfinite: bool = False) -> np.ndarray:
    pts = np.asarray(value)
    if pts.dtype.kind not in "fiu" or pts.ndim != 2 or pts.shape[1] != 3:
        raise SceneFileError(f"{where}: points must be (N, 3) numbers, got {pts.shape} {pts.dtype}")
    if not keep_nonfinite and not np.all(np.isfinite(pts)):
        raise SceneFileError(f"{where}: points contain NaN or infinity")
    return pts.astype(np.float32)


def _check_camera(cam: BundleCamera, where: str) -> BundleCamera:
    if not _CAMERA_NAME.match(cam.name):
        raise SceneFileError(f"{where}: bad camera name {cam.name!r}")
    at = f"{where}: camera {cam.name}"
    K = _numbers(cam.K, (3, 3), "K", at).astype(np.float64)
    T = _numbers(cam.T_base_cam, (4, 4), "T_base_cam", at).astype(np.float64)
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise SceneFileError(f"{at}: T_base_cam is not a rigid transform")
    image = None if cam.image is None else np.asarray(cam.image)
    if image is not None and (
        image.dtype != np.uint8 or image.ndim not in (2, 3) or image.shape[2:] not in ((), (3,))
    ):
        raise SceneFileError(f"{at}: image must be (H, W[, 3]) uint8")
    depth = None
    if cam.depth is not None:
        depth = _numbers(cam.depth, (None, None), "depth", at).astype(np.float32)
        if (depth < 0).any():
            raise SceneFileError(f"{at}: depth must be >= 0 (0 where missing)")
        if image is not None and image.shape[:2] != depth.shape:
            raise SceneFileError(f"{at}: image and depth differ in size")
    return BundleCamera(cam.name, K, T, image, depth)


def _plane(value: object, where: str) -> np.ndarray:
    return _numbers(value, (4,), "table_plane (a, b, c, d)", where).astype(np.float64)


def write_bundle(path: str | Path, bundle: Bundle) -> Path:
    """Write a bundle as .npz (compressed); returns the path written."""
    path = Path(path)
    where = str(path)
    if path.suffix != ".npz":
        raise SceneFileError(f"{path}: a bundle is a .npz file")
    arrays: dict[str, np.ndarray] = {"points": _points(bundle.points, where)}
    viewpoints = np.asarray(bundle.viewpoints).reshape(-1, 3)
    arrays["viewpoints"] = _numbers(viewpoints, (None, 3), "viewpoints", where).astype(np.float64)
    cameras = [_check_camera(c, where) for c in bundle.cameras]
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise SceneFileError(f"{path}: camera names repeat: {names}")
    arrays["cameras"] = np.array(names, dtype=np.str_).reshape(-1)
    for c in cameras:
        arrays[f"{c.name}_K"] = c.K
        arrays[f"{c.name}_T_base_cam"] = c.T_base_cam
        if c.image is not None:
            arrays[f"{c.name}_image"] = c.image
        if c.depth is not None:
            arrays[f"{c.name}_depth"] = c.depth
    if bundle.table_plane is not None:
        arrays["table_plane"] = _plane(bundle.table_plane, where)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
    return path


def read_bundle(path: str | Path, keep_nonfinite: bool = False) -> Bundle:
    """Read a .npz bundle; SceneFileError if it is not one."""
    path = Path(path)
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            files = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise SceneFileError(f"{path}: cannot read it as a .npz file: {exc}") from exc
    if "points" not in files:
        raise SceneFileError(f"{path}: a scene bundle needs a 'points' array")
    points = _points(files["points"], where, keep_nonfinite)
    viewpoints = _numbers(files.get("viewpoints", np.zeros((0, 3))), (None, 3), "viewpoints", where)
    names = files.get("cameras", np.zeros(0, dtype=np.str_))
    if names.dtype.kind != "U" or names.ndim != 1:
        raise SceneFileError(f"{path}: 'cameras' must be a 1-D array of names")
    cameras = []
    for name in (str(n) for n in names):
        try:
            cam = BundleCamera(
                name,
                files[f"{name}_K"],
                files[f"{name}_T_base_cam"],
                files.get(f"{name}_image"),
                files.get(f"{name}_depth"),
            )
        except KeyError as exc:
            raise SceneFileError(f"{path}: camera {name} lacks {exc.args[0]}") from None
        cameras.append(_check_camera(cam, where))
    plane = None if "table_plane" not in files else _plane(files["table_plane"], where)
    return Bundle(points, viewpoints.astype(np.float64), tuple(cameras), plane)


def read_pcd(path: str | Path, keep_nonfinite: bool = False) -> np.ndarray:
    """The x, y, z fields of a .pcd file (ASCII or binary), as (N, 3) float32."""
    from pypcd4.pypcd4 import PointCloud as PcdCloud

    try:
        cloud = PcdCloud.from_path(Path(path))
    except Exception as exc:  # pypcd4 raises several types on bad files
        raise SceneFileError(f"{path}: cannot read it as a .pcd file: {exc}") from exc
    missing = {"x", "y", "z"} - set(cloud.fields)
    if missing:
        raise SceneFileError(f"{path}: the .pcd file has no {', '.join(sorted(missing))} field")
    xyz = cloud.numpy(("x", "y", "z"))
    if not keep_nonfinite:
        xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    return _points(xyz, str(path), keep_nonfinite)


def write_pcd(path: str | Path, points: np.ndarray) -> Path:
    """Write points (N, 3) as a binary .pcd file."""
    from pypcd4.pypcd4 import PointCloud as PcdCloud

    path = Path(path)
    PcdCloud.from_xyz_points(_points(points, str(path))).save(path)
    return path


def read_ply(path: str | Path, keep_nonfinite: bool = False) -> np.ndarray:
    """The vertex x, y, z of a .ply file (ASCII or binary), as (N, 3) float32."""
    from plyfile import PlyData

    try:
        ply = PlyData.read(str(path))
    except Exception as exc:  # plyfile raises several types on bad files
        raise SceneFileError(f"{path}: cannot read it as a .ply file: {exc}") from exc
    if "vertex" not in ply:
        raise SceneFileError(f"{path}: the .ply file has no vertex element")
    vertex = ply["vertex"].data
    if not {"x", "y", "z"} <= set(vertex.dtype.names or ()):
        raise SceneFileError(f"{path}: the .ply file's vertices have no x, y, z")
    xyz = np.column_stack([vertex["x"], vertex["y"], vertex["z"]])
    return _points(xyz, str(path), keep_nonfinite)


def write_ply(path: str | Path, points: np.ndarray, binary: bool = True) -> Path:
    """Write points (N, 3) as a .ply file of vertices."""
    from plyfile import PlyData, PlyElement

    path = Path(path)
    pts = _points(points, str(path))
    vertex = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    vertex["x"], vertex["y"], vertex["z"] = pts.T
    PlyData([PlyElement.describe(vertex, "vertex")], text=not binary).write(str(path))
    return path


def read_scene_file(path: str | Path, keep_nonfinite: bool = False) -> Bundle:
    """A bundle from a .npz bundle, or points alone from a .pcd or .ply file."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in POINT_SUFFIXES:
        raise SceneFileError(f"{path}: expected a .npz bundle, a .pcd or a .ply file")
    if not path.is_file():
        raise SceneFileError(f"{path}: no such file")
    if suffix == ".npz":
        return read_bundle(path, keep_nonfinite)
    if suffix == ".pcd":
        return Bundle(read_pcd(path, keep_nonfinite))
    return Bundle(read_ply(path, keep_nonfinite))
