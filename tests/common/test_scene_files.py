"""Scene files (common.scene_files): bundles (.npz of conventions.md) and .pcd/.ply clouds, round
trips, other tools' files, bad files."""

from __future__ import annotations

import numpy as np
import pytest
from plyfile import PlyData, PlyElement
from pypcd4 import PointCloud as PcdCloud

from stair_grasp.common.scene_files import (
    Bundle,
    BundleCamera,
    SceneFileError,
    read_bundle,
    read_pcd,
    read_ply,
    read_scene_file,
    write_bundle,
    write_pcd,
    write_ply,
)


def _bundle() -> Bundle:
    rng = np.random.default_rng(0)
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = (-0.15, 0.06, 0.55)
    cams = (
        BundleCamera(
            "stereo",
            K,
            T,
            rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
            rng.uniform(0, 2, (48, 64)).astype(np.float32),
        ),
        BundleCamera("tof", K, T, rng.integers(0, 255, (14, 17), dtype=np.uint8), None),
    )
    points = rng.uniform(-1, 1, (500, 3)).astype(np.float32)
    return Bundle(points, np.array([[-0.15, 0.06, 0.55], [-0.15, 0.0, 0.62]]), cams)


def test_bundle_round_trip_keeps_every_array(tmp_path) -> None:
    b = _bundle()
    path = write_bundle(tmp_path / "scene.npz", b)
    with np.load(path, allow_pickle=False) as z:  # the documented keys, plain numpy
        assert z["points"].dtype == np.float32 and z["points"].shape == (500, 3)
        assert z["viewpoints"].dtype == np.float64
        assert list(z["cameras"]) == ["stereo", "tof"]
        assert z["stereo_K"].shape == (3, 3) and z["stereo_T_base_cam"].shape == (4, 4)
        assert z["stereo_image"].dtype == np.uint8 and z["stereo_depth"].dtype == np.float32
        assert "tof_depth" not in z.files
    back = read_bundle(path)
    np.testing.assert_array_equal(back.points, b.points)
    np.testing.assert_array_equal(back.viewpoints, b.viewpoints)
    for got, want in zip(back.cameras, b.cameras, strict=True):
        assert got.name == want.name
        np.testing.assert_array_equal(got.K, want.K)
        np.testing.assert_array_equal(got.T_base_cam, want.T_base_cam)
        np.testing.assert_array_equal(got.image, want.image)
        if want.depth is None:
            assert got.depth is None
        else:
            np.testing.assert_array_equal(got.depth, want.depth)


def test_points_alone_is_a_bundle(tmp_path) -> None:
    path = tmp_path / "bare.npz"
    np.savez(path, points=np.zeros((3, 3), np.float64))
    b = read_bundle(path)
    assert b.points.dtype == np.float32 and b.cameras == () and b.viewpoints.shape == (0, 3)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path, binary: bool) -> None:
    pts = _bundle().points
    path = write_ply(tmp_path / "c.ply", pts, binary=binary)
    np.testing.assert_array_equal(read_ply(path), pts)
    np.testing.assert_array_equal(read_scene_file(path).points, pts)


def test_pcd_round_trip(tmp_path) -> None:
    pts = _bundle().points
    path = write_pcd(tmp_path / "c.pcd", pts)
    np.testing.assert_array_equal(read_pcd(path), pts)
    np.testing.assert_array_equal(read_scene_file(path).points, pts)


def test_ascii_pcd_from_another_tool_reads(tmp_path) -> None:
    path = tmp_path / "ascii.pcd"
    path.write_text(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
        "0.5 0.1 -0.1\n0.6 0.2 nan\n0.7 -0.2 0.05\n"
    )
    pts = read_pcd(path)  # the NaN point (an organised cloud's hole) is dropped
    np.testing.assert_allclose(pts, [[0.5, 0.1, -0.1], [0.7, -0.2, 0.05]], rtol=1e-6)


def test_bad_files_are_bundle_errors(tmp_path) -> None:
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    np.savez(tmp_path / "nopoints.npz", cloud=np.zeros((3, 3)))
    np.savez(tmp_path / "nan.npz", points=np.array([[0.0, np.nan, 0.0]]))
    np.savez(tmp_path / "flat.npz", points=np.zeros(6))
    np.savez(tmp_path / "pickled.npz", points=np.array([object()], dtype=object))
    np.savez(tmp_path / "nocam.npz", points=np.zeros((1, 3)), cameras=np.array(["tof"]))
    (tmp_path / "junk.ply").write_text("ply\nformat nonsense\n")
    (tmp_path / "junk.pcd").write_text("hello")
    for name in (
        "junk.npz",
        "nopoints.npz",
        "nan.npz",
        "flat.npz",
        "pickled.npz",
        "nocam.npz",
        "junk.ply",
        "junk.pcd",
        "missing.npz",
    ):
        with pytest.raises(SceneFileError):
            read_scene_file(tmp_path / name)
    with pytest.raises(SceneFileError):
        read_scene_file(tmp_path / "cloud.xyz")


def test_writing_a_bad_bundle_is_refused(tmp_path) -> None:
    b = _bundle()
    with pytest.raises(SceneFileError):
        write_bundle(tmp_path / "x.txt", b)
    with pytest.raises(SceneFileError):
        write_bundle(tmp_path / "x.npz", Bundle(np.full((2, 3), np.inf)))
    cam = b.cameras[0]
    odd = BundleCamera(cam.name, cam.K, cam.T_base_cam, cam.image, np.zeros((5, 5), np.float32))
    with pytest.raises(SceneFileError):
        write_bundle(tmp_path / "x.npz", Bundle(b.points, cameras=(odd,)))
    with pytest.raises(SceneFileError):
        write_bundle(tmp_path / "x.npz", Bundle(b.points, cameras=(cam, cam)))
    with pytest.raises(SceneFileError):
        write_bundle(
            tmp_path / "x.npz",
            Bundle(b.points, cameras=(BundleCamera("a b", cam.K, cam.T_base_cam),)),
        )


def test_table_plane_round_trips_and_is_optional(tmp_path) -> None:
    b = _bundle()
    plane = np.array([0.0, 0.0, 1.0, 0.1])
    path = write_bundle(tmp_path / "plane.npz", Bundle(b.points, table_plane=plane))
    np.testing.assert_array_equal(read_bundle(path).table_plane, plane)
    assert read_bundle(write_bundle(tmp_path / "none.npz", b)).table_plane is None
    np.savez(tmp_path / "bad.npz", points=b.points, table_plane=np.zeros(3))
    with pytest.raises(SceneFileError, match="table_plane"):
        read_bundle(tmp_path / "bad.npz")


def test_nonfinite_points_kept_only_when_asked(tmp_path) -> None:
    pts = np.array([[0.5, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.6, 0.1, np.inf]], np.float32)
    np.savez(tmp_path / "holes.npz", points=pts)
    ply = tmp_path / "holes.ply"
    vertex = np.array([tuple(p) for p in pts], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(ply))
    pcd = tmp_path / "holes.pcd"
    PcdCloud.from_xyz_points(pts).save(pcd)
    for path in (tmp_path / "holes.npz", ply, pcd):
        kept = read_scene_file(path, keep_nonfinite=True).points
        assert kept.shape == (3, 3) and np.isnan(kept[1, 0]) and np.isinf(kept[2, 2])
    for path in (tmp_path / "holes.npz", ply):
        with pytest.raises(SceneFileError, match="NaN"):
            read_scene_file(path)
    np.testing.assert_array_equal(read_scene_file(pcd).points, pts[:1])


def test_files_of_other_tools_without_xyz_are_refused(tmp_path) -> None:
    faces = tmp_path / "faces.ply"
    face = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "i4", (3,))])
    PlyData([PlyElement.describe(face, "face")]).write(str(faces))
    xy = tmp_path / "xy.ply"
    vertex = np.array([(0.0, 1.0)], dtype=[("x", "f4"), ("y", "f4")])
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(xy))
    rgb = tmp_path / "rgb.pcd"
    rgb.write_text(
        "VERSION 0.7\nFIELDS x y rgb\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n0.5 0.1 0\n"
    )
    for path, match in ((faces, "no vertex"), (xy, "no x, y, z"), (rgb, "no z field")):
        with pytest.raises(SceneFileError, match=match):
            read_scene_file(path)


@pytest.mark.parametrize(
    "arrays",
    [
        {"tof_K": np.array([["a"] * 3] * 3), "tof_T_base_cam": np.eye(4)},  # K of strings
        {"tof_K": np.eye(3), "tof_T_base_cam": np.eye(4), "tof_depth": np.array([["x"]])},
        {"tof_K": np.eye(3), "tof_T_base_cam": np.full((4, 4), 2.0)},  # not rigid
        {"tof_K": np.eye(3), "tof_T_base_cam": np.eye(4), "tof_depth": -np.ones((2, 2))},
        {"tof_K": np.eye(3), "tof_T_base_cam": np.eye(4), "tof_image": np.ones((2, 2))},
    ],
)
def test_bad_camera_arrays_are_scene_file_errors(tmp_path, arrays) -> None:
    path = tmp_path / "cam.npz"
    np.savez(path, points=np.zeros((1, 3)), cameras=np.array(["tof"]), **arrays)
    with pytest.raises(SceneFileError, match="camera tof"):
        read_bundle(path)


def test_viewpoints_of_strings_are_a_scene_file_error(tmp_path) -> None:
    np.savez(tmp_path / "v.npz", points=np.zeros((1, 3)), viewpoints=np.array([["a", "b", "c"]]))
    with pytest.raises(SceneFileError, match="viewpoints"):
        read_bundle(tmp_path / "v.npz")
