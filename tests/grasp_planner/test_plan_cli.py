"""`stair-grasp plan` on scene files: bundles (.npz), .ply and .pcd; JSON and table; bad input."""

from __future__ import annotations

import argparse
import functools
import json
import re
from pathlib import Path

import numpy as np
import pytest
from planner_fakes import FittedScorer
from plyfile import PlyData, PlyElement
from pypcd4 import PointCloud as PcdCloud
from synthetic_clouds import TABLE_Z, box_on_table, rod, table

from stair_grasp.grasp_planner import cli, pipeline
from stair_grasp.grasp_planner.errors import SceneInputError, SettingsError
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.scene_input import checked, load_scene_file
from stair_grasp.grasp_planner.settings import PlannerSettings, SceneChecks

SMALL = """
[points]
count = 12
[orientations]
per_point = 10
"""


def box_scene_points() -> np.ndarray:
    return box_on_table().astype(np.float32)


@pytest.fixture(scope="module")
def scorer() -> FittedScorer:
    return FittedScorer()


@pytest.fixture(autouse=True)
def fitted_scorer(monkeypatch: pytest.MonkeyPatch, scorer: FittedScorer) -> None:
    planner = functools.partial(pipeline.Planner, scorer=scorer, point_classifier=None)
    monkeypatch.setattr(pipeline, "Planner", planner)


def run(capsys: pytest.CaptureFixture[str], tmp_path: Path, *argv: str) -> tuple[int, str, str]:
    settings = tmp_path / "small.toml"
    settings.write_text(SMALL)
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["plan", *argv, "--settings", str(settings)])
    code = args.func(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_bundle_json_is_the_conventions(capsys, tmp_path: Path) -> None:
    path = tmp_path / "scene.npz"
    np.savez(path, points=box_scene_points(), viewpoints=np.array([[-0.15, 0.0, 0.62]]))
    code, out, _ = run(capsys, tmp_path, str(path), "--json", "--top", "3")
    assert code == cli.EXIT_OK
    doc = json.loads(out)
    assert doc["frame_id"] == "base" and 1 <= len(doc["grasps"]) <= 3
    for rank, g in enumerate(doc["grasps"], start=1):
        assert g["rank"] == rank and 0.0 <= g["score"] <= 1.0
        assert len(g["palm_pose"]["position"]) == 3 and len(g["palm_pose"]["quaternion"]) == 4
        assert abs(np.linalg.norm(g["palm_pose"]["quaternion"]) - 1) < 1e-6
        assert 0.0 <= g["spread"] <= np.pi and 0.0 <= g["preshape"] <= 2.44
        assert len(g["joints"]) == 7 and set(g["features"]) == set(FEATURE_NAMES)


def test_pinches_are_printed_as_grasp_json_version_2_only_when_asked(capsys, tmp_path) -> None:
    path = tmp_path / "marker.npz"
    points = np.r_[table(), rod((0.6, 0.0), (1.0, 0.2))].astype(np.float32)
    np.savez(path, points=points, viewpoints=np.array([[-0.15, 0.0, 0.62]]))
    code, out, _ = run(capsys, tmp_path, str(path), "--json", "--hand-only", "--top", "200")
    assert code == cli.EXIT_OK
    held = json.loads(out)
    assert "version" not in held and all("descent" not in g for g in held["grasps"])
    args = (str(path), "--json", "--hand-only", "--top", "200", "--pinches")
    code, out, _ = run(capsys, tmp_path, *args)
    doc = json.loads(out)
    assert code == cli.EXIT_OK and doc["version"] == 2
    assert any(g["descent"] > 0.0 for g in doc["grasps"])  # scored by the packaged pinch model
    code, out, _ = run(capsys, tmp_path, str(path), "--hand-only", "--pinches")
    assert code == cli.EXIT_OK and "descent" in out.splitlines()[0]


def test_hand_only_prints_null_joints(capsys, tmp_path: Path) -> None:
    path = tmp_path / "scene.npz"
    np.savez(path, points=box_scene_points())
    code, out, _ = run(capsys, tmp_path, str(path), "--json", "--hand-only", "--top", "2")
    assert code == cli.EXIT_OK
    assert all(g["joints"] is None for g in json.loads(out)["grasps"])


def write_ply(path: Path, points: np.ndarray) -> None:
    vertex = np.array([tuple(p) for p in points], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(path))


def test_ply_and_pcd_give_a_table(capsys, tmp_path: Path) -> None:
    pts = box_scene_points()
    ply, pcd = tmp_path / "scene.ply", tmp_path / "scene.pcd"
    write_ply(ply, pts)
    PcdCloud.from_xyz_points(pts).save(pcd)
    assert np.allclose(load_scene_file(ply).points, pts)
    assert np.allclose(load_scene_file(pcd).points, pts)
    code, out, _ = run(capsys, tmp_path, str(pcd), "--top", "2", "--hand-only")
    assert code == cli.EXIT_OK
    lines = out.splitlines()
    assert lines[0].split()[:2] == ["rank", "score"] and lines[1].split()[0] == "1"
    assert "stages: points" in out and "counts: cloud" in out


def test_bundle_cameras_are_read(tmp_path: Path) -> None:
    path = tmp_path / "views.npz"
    K, T = np.diag([300.0, 300.0, 1.0]), np.eye(4)
    np.savez(
        path,
        points=box_scene_points(),
        cameras=np.array(["tof"]),
        tof_K=K,
        tof_T_base_cam=T,
        tof_image=np.zeros((12, 16), np.uint8),
        tof_depth=np.ones((12, 16), np.float32),
    )
    scene = load_scene_file(path)
    assert len(scene.views) == 1 and scene.views[0].name == "tof"
    assert scene.views[0].image.shape == (12, 16) and np.allclose(scene.views[0].K, K)
    np.savez(path, points=box_scene_points(), cameras=np.array(["tof"]), tof_K=K)
    with pytest.raises(SceneInputError, match="lacks"):
        load_scene_file(path)


def test_bundle_holes_are_counted_and_its_table_plane_is_taken(tmp_path: Path) -> None:
    pts = box_scene_points()
    pts[::40] = np.nan  # an organised cloud's holes
    path = tmp_path / "holes.npz"
    np.savez(path, points=pts, table_plane=np.array([0.0, 0.0, 1.0, -TABLE_Z]))
    scene = load_scene_file(path)
    assert len(scene.points) == len(pts)  # kept for `checked`, which drops and counts them
    np.testing.assert_array_equal(scene.table_plane, [0.0, 0.0, 1.0, -TABLE_Z])
    ok = checked(scene, SceneChecks())
    assert ok.dropped_nonfinite == len(pts[::40]) and np.all(np.isfinite(ok.points))


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ({"points": box_scene_points() * 1000}, "millimetres"),
        ({"points": np.zeros((0, 3), np.float32)}, "empty"),
        ({"cloud": box_scene_points()}, "'points'"),
        ({"points": np.zeros((5, 2), np.float32)}, r"\(N, 3\)"),
    ],
)
def test_bad_bundles_exit_2_with_the_reason(capsys, tmp_path: Path, content, match) -> None:
    path = tmp_path / "bad.npz"
    np.savez(path, **content)
    code, out, err = run(capsys, tmp_path, str(path), "--json")
    assert code == cli.EXIT_BAD_INPUT and out == ""
    assert re.search(match, err)


def test_unreadable_files_exit_2(capsys, tmp_path: Path) -> None:
    assert run(capsys, tmp_path, str(tmp_path / "none.npz"))[0] == cli.EXIT_BAD_INPUT
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"not a ply")
    code, _, err = run(capsys, tmp_path, str(junk))
    assert code == cli.EXIT_BAD_INPUT and "cannot read" in err
    other = tmp_path / "scene.xyz"
    other.write_text("0 0 0\n")
    assert "expected a .npz" in run(capsys, tmp_path, str(other))[2]


def test_no_grasp_exits_1_with_the_reason(capsys, tmp_path: Path) -> None:
    path = tmp_path / "table.npz"
    np.savez(path, points=box_scene_points()[box_scene_points()[:, 2] < TABLE_Z + 0.001])
    code, out, err = run(capsys, tmp_path, str(path), "--json")
    assert code == cli.EXIT_NO_GRASP
    assert json.loads(out)["grasps"] == [] and "nothing above the table" in err


def test_settings_toml_and_env(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('top_k = 3\n[orientations]\nmode = "uniform"\nstandoff = [0.0, 0.02]\n')
    s = PlannerSettings.load({"STAIR_PLANNER_CONFIG": str(path), "STAIR_PLANNER_SEED": "7"})
    assert (s.top_k, s.seed, s.orientations.mode) == (3, 7, "uniform")
    assert s.orientations.standoff == (0.0, 0.02)
    path.write_text("[orientations]\nmode = 'sideways'\n")
    with pytest.raises(SettingsError, match="mode"):
        PlannerSettings().with_toml(path)
    path.write_text("nonsense = 1\n")
    with pytest.raises(SettingsError, match="unknown"):
        PlannerSettings().with_toml(path)
    s = PlannerSettings.load({"STAIR_PLANNER_DEEP_FIRST": "0"})
    assert s.deep_first == 0
    with pytest.raises(SettingsError, match="deep_first"):
        PlannerSettings.load({"STAIR_PLANNER_DEEP_FIRST": "-1"})
