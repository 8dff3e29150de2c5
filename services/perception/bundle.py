"""Scene bundles (.npz, the format of conventions.md) and plain point-cloud files (.pcd, .ply).

This module depends only on numpy, pypcd4 and plyfile (no service code, no schemas), so that any
program, the planner's offline `plan` included, can read and write bundles with it.

A bundle holds `points` (N, 3) float32 in `base` (required), `viewpoints` (K, 3) float64,
`cameras` (C,) str and per camera `<cam>_K`, `<cam>_T_base_cam`, `<cam>_image`, `<cam>_depth`.
A .pcd or .ply file means `points` alone.
"""

from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement
from pypcd4 import PointCloud as PcdCloud  # type: ignore[attr-defined]

POINT_SUFFIXES = (".npz", ".pcd", ".ply")
_CAMERA_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]*$")


class BundleError(ValueError):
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


def _check_points(points: np.ndarray, where: str) -> np.ndarray:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.dtype.kind not in "fiu":
        raise BundleError(f"{where}: points must be (N, 3) numbers, got {pts.shape} {pts.dtype}")
    if not np.all(np.isfinite(pts)):
        raise BundleError(f"{where}: points contain NaN or infinity")
    return pts.astype(np.float32)


def _check_camera(cam: BundleCamera, where: str) -> BundleCamera:
    if not _CAMERA_NAME.match(cam.name):
        raise BundleError(f"{where}: bad camera name {cam.name!r}")
    K, T = np.asarray(cam.K, float), np.asarray(cam.T_base_cam, float)
    if K.shape != (3, 3) or T.shape != (4, 4) or not np.all(np.isfinite(K)):
        raise BundleError(f"{where}: camera {cam.name}: K must be finite 3x3, T_base_cam 4x4")
    if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise BundleError(f"{where}: camera {cam.name}: T_base_cam is not a rigid transform")
    image = None if cam.image is None else np.asarray(cam.image)
    depth = None if cam.depth is None else np.asarray(cam.depth)
    if image is not None and (
        image.dtype != np.uint8 or image.ndim not in (2, 3) or image.shape[2:] not in ((), (3,))
    ):
        raise BundleError(f"{where}: camera {cam.name}: image must be (H, W[, 3]) uint8")
    if depth is not None:
        if depth.ndim != 2 or not np.all(np.isfinite(depth)) or (depth < 0).any():
            raise BundleError(f"{where}: camera {cam.name}: depth must be (H, W), finite, >= 0")
        depth = depth.astype(np.float32)
        if image is not None and image.shape[:2] != depth.shape:
            raise BundleError(f"{where}: camera {cam.name}: image and depth differ in size")
    return BundleCamera(cam.name, K, T, image, depth)


def write_bundle(path: str | Path, bundle: Bundle) -> Path:
    """Write a bundle as .npz (compressed); returns the path written."""
    path = Path(path)
    if path.suffix != ".npz":
        raise BundleError(f"{path}: a bundle is a .npz file")
    arrays: dict[str, np.ndarray] = {"points": _check_points(bundle.points, str(path))}
    viewpoints = np.asarray(bundle.viewpoints, dtype=np.float64).reshape(-1, 3)
    arrays["viewpoints"] = viewpoints
    cameras = [_check_camera(c, str(path)) for c in bundle.cameras]
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise BundleError(f"{path}: camera names repeat: {names}")
    arrays["cameras"] = np.array(names, dtype=np.str_).reshape(-1)
    for c in cameras:
        arrays[f"{c.name}_K"] = c.K
        arrays[f"{c.name}_T_base_cam"] = c.T_base_cam
        if c.image is not None:
            arrays[f"{c.name}_image"] = c.image
        if c.depth is not None:
            arrays[f"{c.name}_depth"] = c.depth
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
    return path


def read_bundle(path: str | Path) -> Bundle:
    """Read a .npz bundle (never unpickling anything); BundleError if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            files = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise BundleError(f"{path}: not a readable .npz file: {exc}") from exc
    if "points" not in files:
        raise BundleError(f"{path}: no 'points' array")
    points = _check_points(files["points"], str(path))
    viewpoints = np.asarray(files.get("viewpoints", np.zeros((0, 3))), dtype=np.float64)
    if viewpoints.ndim != 2 or viewpoints.shape[1] != 3 or not np.all(np.isfinite(viewpoints)):
        raise BundleError(f"{path}: viewpoints must be (K, 3) finite")
    names = files.get("cameras", np.zeros(0, dtype=np.str_))
    if names.dtype.kind != "U" or names.ndim != 1:
        raise BundleError(f"{path}: 'cameras' must be a 1-D array of names")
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
            raise BundleError(f"{path}: camera {name} lacks {exc.args[0]}") from None
        cameras.append(_check_camera(cam, str(path)))
    return Bundle(points, viewpoints, tuple(cameras))


def read_pcd(path: str | Path) -> np.ndarray:
    """The x, y, z fields of a .pcd file (ASCII or binary), as (N, 3) float32."""
    try:
        cloud = PcdCloud.from_path(Path(path))
        xyz = cloud.numpy(("x", "y", "z"))
    except Exception as exc:  # pypcd4 raises several types on bad files
        raise BundleError(f"{path}: not a readable .pcd file with x, y, z: {exc}") from exc
    return _check_points(xyz[np.all(np.isfinite(xyz), axis=1)], str(path))


def write_pcd(path: str | Path, points: np.ndarray) -> Path:
    """Write points (N, 3) as a binary .pcd file."""
    path = Path(path)
    PcdCloud.from_xyz_points(_check_points(points, str(path))).save(path)
    return path


def read_ply(path: str | Path) -> np.ndarray:
    """The vertex x, y, z of a .ply file (ASCII or binary), as (N, 3) float32."""
    try:
        vertex = PlyData.read(str(path))["vertex"]
        xyz = np.column_stack([vertex["x"], vertex["y"], vertex["z"]])
    except Exception as exc:  # plyfile raises several types on bad files
        raise BundleError(f"{path}: not a readable .ply file with vertex x, y, z: {exc}") from exc
    return _check_points(xyz, str(path))


def write_ply(path: str | Path, points: np.ndarray, binary: bool = True) -> Path:
    """Write points (N, 3) as a .ply file of vertices."""
    path = Path(path)
    pts = _check_points(points, str(path))
    vertex = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    vertex["x"], vertex["y"], vertex["z"] = pts.T
    PlyData([PlyElement.describe(vertex, "vertex")], text=not binary).write(str(path))
    return path


def read_scene_file(path: str | Path) -> Bundle:
    """A bundle from a .npz bundle, or points alone from a .pcd or .ply file."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return read_bundle(path)
    if suffix == ".pcd":
        return Bundle(read_pcd(path))
    if suffix == ".ply":
        return Bundle(read_ply(path))
    raise BundleError(f"{path}: unknown scene file type (use one of {', '.join(POINT_SUFFIXES)})")
