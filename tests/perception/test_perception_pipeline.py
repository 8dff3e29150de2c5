"""The pipeline on simulator frames, against the simulator's true geometry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stair_grasp.perception.pipeline import Pipeline
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.simulator.physics import TABLE_TOP_Z


@pytest.fixture(scope="module")
def fused(sim):
    pipeline = Pipeline(PerceptionSettings())
    scene, timings = pipeline.run(sim.frames, [])
    return pipeline, scene, timings


def test_fused_cloud_matches_true_surfaces(sim, fused) -> None:
    _, scene, _ = fused
    assert len(scene.points) > 5000
    d = sim.surface_distance(scene.points)
    assert np.median(d) <= 0.005
    assert np.percentile(d, 90) <= 0.015
    assert len(scene.viewpoints) == 2 and scene.sensors_missing == []


def test_table_plane_within_1cm_and_1deg(fused) -> None:
    _, scene, _ = fused
    a, _, c, d = scene.table_plane
    assert np.degrees(np.arccos(c)) <= 1.0
    height_at_workspace = -(d + a * 0.575) / c  # at the workspace centre, y = 0
    assert abs(height_at_workspace - TABLE_TOP_Z) <= 0.01


def _in_workspace(sim, camera: str, depth: np.ndarray) -> np.ndarray:
    """Pixels whose true surface point lies over the workspace (x 0.40-0.75, |y| <= 0.30)."""
    info = sim.frames[camera].info
    v, u = np.indices(depth.shape)
    K = info.K
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1)
    base = cam @ info.T_base_cam[:3, :3].T + info.T_base_cam[:3, 3]
    return (depth > 0) & (np.abs(base[..., 0] - 0.575) <= 0.175) & (np.abs(base[..., 1]) <= 0.3)


def test_stereo_has_holes_on_textureless_surfaces_and_tof_fills_them(sim, fused) -> None:
    pipeline, scene, _ = fused
    depth_truth, geom = sim.pixel_truth("stereo")
    stereo = pipeline.sensor_cloud(sim.frames["stereo"]).view.depth
    tof_view = pipeline.sensor_cloud(sim.frames["tof"]).view.depth
    table = (geom == sim.geom_names.index("table_top")) & _in_workspace(sim, "stereo", depth_truth)
    bowl = np.isin(geom, sim.geom_ids("obj_bowl_0"))
    textured = np.isin(geom, sim.geom_ids("obj_block_0") + sim.geom_ids("obj_box_0"))
    seen = stereo > 0
    # Figure 3: stereo misses the plain tabletop and the bowl's surface, sees textured objects
    assert seen[table].mean() < 0.1
    assert seen[bowl].mean() < 0.4
    assert seen[textured].mean() > 0.5
    # the ToF camera sees most of the table and the bowl
    tof_truth, tof_geom = sim.pixel_truth("tof")
    tof_seen = tof_view > 0
    tof_table = (tof_geom == sim.geom_names.index("table_top")) & _in_workspace(
        sim, "tof", tof_truth
    )
    assert tof_seen[tof_table].mean() > 0.9
    assert tof_seen[np.isin(tof_geom, sim.geom_ids("obj_bowl_0"))].mean() > 0.5
    # ... and fills the stereo camera's registered depth there, close to the truth
    registered = next(c for c in scene.cameras if c.name == "stereo").depth
    filled = registered > 0
    assert filled[table].mean() > 0.8 and filled[bowl].mean() > 0.6
    both = filled & (depth_truth > 0) & (table | bowl)
    assert np.median(np.abs(registered[both] - depth_truth[both])) < 0.01


def test_each_camera_view_is_registered_to_its_image(sim, fused) -> None:
    _, scene, _ = fused
    for view in scene.cameras:
        info = sim.frames[view.name].info
        assert view.image.shape[:2] == view.depth.shape == (info.height, info.width)
        np.testing.assert_allclose(view.T_base_cam, info.T_base_cam)
        truth, _ = sim.pixel_truth(view.name)
        workspace = _in_workspace(sim, view.name, truth)
        ok = (view.depth > 0) & workspace
        assert ok.sum() > 0.9 * workspace.sum()
        assert np.median(np.abs(view.depth[ok] - truth[ok])) < 0.005


def test_a_scene_from_one_sensor_names_the_other_missing(sim) -> None:
    scene, _ = Pipeline(PerceptionSettings()).run({"tof": sim.frames["tof"]}, ["stereo"])
    assert scene.sensors_missing == ["stereo"]
    assert [c.name for c in scene.cameras] == ["tof"]
    assert np.median(sim.surface_distance(scene.points)) <= 0.005


def test_timings_name_every_stage(fused) -> None:
    _, _, timings = fused
    stages = {f"{s}.{step}" for s in ("tof", "stereo") for step in ("depth", "points", "outliers")}
    assert stages | {"merge", "plane", "register"} <= set(timings)
    assert all(t >= 0 for t in timings.values())


def test_each_frame_is_processed_once_per_camera_pose(sim) -> None:
    pipeline = Pipeline(PerceptionSettings())
    pipeline.run(sim.frames, [])
    restamped = {
        k: dataclasses.replace(f, info=dataclasses.replace(f.info, stamp=f.info.stamp + 1.0))
        for k, f in sim.frames.items()
    }
    _, timings = pipeline.run(restamped, [])
    assert "stereo.depth" not in timings and "tof.depth" not in timings  # cached
    T = sim.frames["tof"].info.T_base_cam.copy()
    T[2, 3] += 0.01  # the mast moved: the ToF points move with it
    moved = dict(
        restamped,
        tof=dataclasses.replace(
            sim.frames["tof"], info=dataclasses.replace(sim.frames["tof"].info, T_base_cam=T)
        ),
    )
    _, timings = pipeline.run(moved, [])
    assert "tof.depth" in timings and "stereo.depth" not in timings


def test_a_frame_that_cannot_be_matched_leaves_its_sensor_out(sim) -> None:
    tiny = np.zeros((40, 60, 3), np.uint8)
    info = dataclasses.replace(sim.frames["stereo"].info, width=60, height=40)
    pair = dataclasses.replace(sim.frames["stereo"].frame, left=tiny, right=tiny)
    frames = dict(
        sim.frames, stereo=dataclasses.replace(sim.frames["stereo"], info=info, frame=pair)
    )
    pipeline = Pipeline(PerceptionSettings())
    scene, _ = pipeline.run(frames, [])
    assert scene.sensors_missing == ["stereo"] and "too narrow" in pipeline.failures["stereo"]
    assert [c.name for c in scene.cameras] == ["tof"]


def test_an_empty_depth_frame_gives_an_empty_scene_not_an_error(sim) -> None:
    f = sim.frames["tof"]
    blank = dataclasses.replace(f.frame, depth=np.zeros_like(f.frame.depth))
    scene, _ = Pipeline(PerceptionSettings()).run({"tof": dataclasses.replace(f, frame=blank)}, [])
    assert scene.points.shape == (0, 3) and scene.table_plane is None


def test_sensors_in_parallel_threads_give_the_scene_of_sensors_in_turn(sim, fused) -> None:
    _, scene, _ = fused
    threaded, timings = Pipeline(PerceptionSettings(parallel_sensors=True)).run(sim.frames, [])
    np.testing.assert_array_equal(threaded.points, scene.points)
    np.testing.assert_array_equal(threaded.table_plane, scene.table_plane)
    for a, b in zip(threaded.cameras, scene.cameras, strict=True):
        np.testing.assert_array_equal(a.depth, b.depth)
    assert set(timings) == set(fused[2])
