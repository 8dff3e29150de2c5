"""The simulated ToF camera and stereo pair: geometry, dropouts, flying pixels, rectification."""

from __future__ import annotations

import os
from dataclasses import replace

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import cv2
import mujoco
import numpy as np
import pytest

from stair_grasp.common.imaging import look_at
from stair_grasp.simulator import physics, scenes, sensors, textures
from stair_grasp.simulator.objects import make_object
from stair_grasp.simulator.scenes import PlacedObject, Scene
from stair_grasp.simulator.sensors import SensorError, StereoCamera, ToFCamera


def _model(objects: tuple[PlacedObject, ...]) -> tuple[mujoco.MjModel, mujoco.MjData]:
    scene = Scene(objects)
    spec = scenes.build_spec(scene)
    textures.apply_textures(spec, scene)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.fixture(scope="module")
def box_world() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A textured box standing on the table in the middle of the workspace."""
    box = make_object("box", np.random.default_rng(3), name="box_0")
    z = physics.TABLE_TOP_Z + 0.0005 - float(box.bounds(None)[0, 2])
    return _model((PlacedObject(box, (0.58, 0.0, z), (0.0, 0.0, 0.0, 1.0)),))


def _ray_geoms(model, data, info) -> np.ndarray:
    """The geom id each pixel's ray hits first (-1: none)."""
    return _ray_cast(model, data, info.K, info.T_base_cam, info.height, info.width)[1]


def _ray_depth(model, data, K, T, h, w):
    """True z-depth of each pixel by MuJoCo ray casting (0 where the ray hits nothing)."""
    return _ray_cast(model, data, K, T, h, w)[0]


def _ray_cast(model, data, K, T, h, w):
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)
    rays = rays.reshape(-1, 3)
    norm = np.linalg.norm(rays, axis=1)
    dirs = (T[:3, :3] @ (rays / norm[:, None]).T).T
    geom, dist = np.zeros(len(dirs), np.int32), np.zeros(len(dirs))
    origin = T[:3, 3].copy()
    mujoco.mj_multiRay(model, data, origin, dirs.ravel(), None, 1, -1, geom, dist, None, h * w, 9.0)
    depth = np.where(dist > 0, dist / norm, 0.0).reshape(h, w)
    return depth, np.where(dist > 0, geom, -1).reshape(h, w)


def test_default_rig_sees_the_workspace_from_the_mast(box_world) -> None:
    model, _ = box_world
    rig = sensors.default_rig(model)
    try:
        for info in rig.infos():
            T, K = info.T_base_cam, info.K
            assert T[0, 3] < 0 and T[2, 3] > 0.4  # behind and above the arm's base
            for x in (0.40, 0.75):
                for y in (-0.30, 0.30):
                    p = np.linalg.inv(T) @ np.array([x, y, physics.TABLE_TOP_Z, 1.0])
                    u, v, _ = K @ (p[:3] / p[2])
                    assert 0 <= u < info.width and 0 <= v < info.height
        assert (rig.tof.info().width, rig.tof.info().height) == (176, 144)
        assert (rig.stereo.info().width, rig.stereo.info().height) == (640, 480)
        assert rig.stereo.info().baseline == pytest.approx(0.12)
    finally:
        rig.close()


def test_tof_depth_follows_the_true_geometry(box_world) -> None:
    model, data = box_world
    cam = ToFCamera(model, look_at(sensors.MAST_TOF_POSITION, sensors.LOOK_AT))
    try:
        frame = cam.capture(data, stamp=3.0)
        info = cam.info(3.0)
    finally:
        cam.close()
    assert frame.depth.shape == frame.amplitude.shape == (144, 176)
    assert frame.stamp == 3.0 and frame.sensor == "tof"
    truth = _ray_depth(model, data, info.K, info.T_base_cam, 144, 176)
    ok = (frame.depth > 0) & (truth > 0)
    assert ok.mean() > 0.6
    assert np.median(np.abs(frame.depth[ok] - truth[ok])) < 0.004
    assert np.all(frame.depth[truth == 0] == 0)  # nothing out of thin air


def _table_top_pixels(model, data, info, x_min: float = 0.0) -> np.ndarray:
    """Pixels whose ray first hits the table's top face (beyond x_min in `base`)."""
    K, T = info.K, info.T_base_cam
    z = _ray_depth(model, data, K, T, info.height, info.width)
    v, u = np.indices(z.shape)
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)
    base = cam @ T[:3, :3].T + T[:3, 3]
    return (z > 0) & (np.abs(base[..., 2] - physics.TABLE_TOP_Z) < 1e-3) & (base[..., 0] > x_min)


def test_tof_loses_dark_surfaces() -> None:
    base = make_object("block", np.random.default_rng(4), name="light")
    z = physics.TABLE_TOP_Z + 0.0005 - float(base.bounds(None)[0, 2])
    light = replace(base, rgba=(0.9, 0.9, 0.9, 1.0))
    dark = replace(base, name="dark", rgba=(0.03, 0.03, 0.03, 1.0))
    model, data = _model(
        (
            PlacedObject(light, (0.58, -0.12, z), (0.0, 0.0, 0.0, 1.0)),
            PlacedObject(dark, (0.58, 0.12, z), (0.0, 0.0, 0.0, 1.0)),
        )
    )
    cam = ToFCamera(model, look_at(sensors.MAST_TOF_POSITION, sensors.LOOK_AT))
    try:
        frame, info = cam.capture(data), cam.info()
    finally:
        cam.close()
    seen = {}
    for name in ("light", "dark"):
        ids = [i for i in range(model.ngeom) if model.geom(i).name.startswith(f"obj_{name}_g")]
        mask = np.isin(_ray_geoms(model, data, info), ids)
        assert mask.sum() > 50
        seen[name] = (frame.depth[mask] > 0).mean()
        amplitude = np.median(frame.amplitude[mask])
        seen[f"{name} amplitude"] = amplitude
    assert seen["light"] > 0.9 and seen["dark"] < 0.2
    assert seen["light amplitude"] > 5 * seen["dark amplitude"]


def test_tof_has_holes_at_grazing_angles() -> None:
    model, data = _model(())
    top = physics.TABLE_TOP_Z
    steep = ToFCamera(model, look_at((0.3, 0.0, 0.5), (0.65, 0.0, top)))
    grazing = ToFCamera(model, look_at((-0.8, 0.0, top + 0.05), (1.0, 0.0, top)))
    try:
        seen_steep, seen_grazing = steep.capture(data), grazing.capture(data)
        table_s = _table_top_pixels(model, data, steep.info())
        table_g = _table_top_pixels(model, data, grazing.info(), x_min=0.35)  # off the edge
    finally:
        steep.close()
        grazing.close()
    assert table_s.mean() > 0.5 and table_g.sum() > 200
    assert (seen_steep.depth[table_s] > 0).mean() > 0.95
    assert (seen_grazing.depth[table_g] > 0).mean() < 0.2  # seen 1-3 degrees off its surface


def test_tof_makes_flying_pixels_across_depth_edges(box_world) -> None:
    model, data = box_world
    cam = ToFCamera(model, look_at(sensors.MAST_TOF_POSITION, sensors.LOOK_AT))
    try:
        frame, info = cam.capture(data), cam.info()
    finally:
        cam.close()
    truth = _ray_depth(model, data, info.K, info.T_base_cam, 144, 176)
    lo = cv2.erode(truth.astype(np.float32), np.ones((3, 3)))
    hi = cv2.dilate(truth.astype(np.float32), np.ones((3, 3)))
    edge = (hi - lo > 0.05) & (lo > 0)
    inside = (frame.depth > lo + 0.01) & (frame.depth < hi - 0.01)  # between near and far
    assert edge.sum() > 20
    assert (inside & edge).sum() > 0.2 * edge.sum()
    assert (inside & ~edge).sum() < 0.01 * (~edge).sum()


def test_stereo_pair_is_rectified_rows_match(box_world) -> None:
    model, data = box_world
    cam = StereoCamera(model, look_at(sensors.MAST_STEREO_POSITION, sensors.LOOK_AT))
    try:
        pair, info = cam.capture(data, stamp=1.5), cam.info(1.5)
    finally:
        cam.close()
    assert pair.left.shape == pair.right.shape == (480, 640, 3)
    np.testing.assert_allclose(cam.T_base_right[:3, :3], info.T_base_cam[:3, :3])
    np.testing.assert_allclose(
        np.linalg.inv(info.T_base_cam) @ cam.T_base_right[:, 3], [0.12, 0, 0, 1], atol=1e-12
    )
    truth = _ray_depth(model, data, info.K, info.T_base_cam, 480, 640)
    grey_l = cv2.cvtColor(pair.left, cv2.COLOR_RGB2GRAY).astype(np.float32)
    grey_r = cv2.cvtColor(pair.right, cv2.COLOR_RGB2GRAY).astype(np.float32)
    # a window on the textured box: the right image shifted by the expected disparity must
    # line up with the left one, with no vertical offset at all
    p = np.linalg.inv(info.T_base_cam) @ np.array([0.58, 0.0, -0.05, 1.0])
    u0, v0 = (info.K @ (p[:3] / p[2]))[:2].astype(int)
    disparity = round(float(info.K[0, 0] * info.baseline / truth[v0, u0]))
    win = (slice(v0 - 16, v0 + 16), slice(u0 - 16, u0 + 16))
    shifted = (win[0], slice(win[1].start - disparity, win[1].stop - disparity))
    window = cv2.createHanningWindow((32, 32), cv2.CV_32F)
    (dx, dy), response = cv2.phaseCorrelate(grey_l[win], grey_r[shifted], window)
    assert response > 0.3
    assert abs(dy) < 0.25  # rows match
    assert abs(dx) < 1.5  # and columns differ by f B / z


def test_renderer_larger_than_the_offscreen_buffer_is_a_typed_error(box_world) -> None:
    model, _ = box_world
    big = sensors.StereoSettings(intrinsics=sensors.Pinhole(4000, 3000, 2000.0))
    with pytest.raises(SensorError):
        StereoCamera(model, look_at(sensors.MAST_STEREO_POSITION, sensors.LOOK_AT), big)
