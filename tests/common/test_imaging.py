"""The shared pinhole projection and camera pose (common/imaging.py)."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.imaging import look_at, project

K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])
SHAPE = (48, 64)


def test_points_land_on_their_pixels_with_their_depth() -> None:
    points = np.array([[0.0, 0.0, 2.0], [0.1, -0.05, 1.0]])
    u, v, z, inside = project(points, K, np.eye(4), SHAPE)
    assert inside.all()
    assert u.tolist() == [32, 42] and v.tolist() == [24, 19]
    assert np.allclose(z, [2.0, 1.0])


def test_points_behind_or_beside_the_camera_are_not_inside() -> None:
    points = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.3, 1.0]])
    u, v, _, inside = project(points, K, np.eye(4), SHAPE)
    assert not inside.any()
    assert (u == 0).all() and (v == 0).all()  # safe to index an image with


def test_the_transform_takes_the_points_into_the_camera_frame() -> None:
    T_cam_base = np.eye(4)
    T_cam_base[:3, 3] = [0.0, 0.0, 1.5]  # the base origin 1.5 m in front of the camera
    u, v, z, inside = project(np.zeros((1, 3)), K, T_cam_base, SHAPE)
    assert inside[0] and (u[0], v[0]) == (32, 24) and np.isclose(z[0], 1.5)


def test_look_at_gives_an_opencv_frame() -> None:
    T = look_at((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], np.array([1.0, 0.0, -1.0]) / np.sqrt(2))
    assert R[2, 1] < 0  # image +y (down) points down in the world
    with pytest.raises(ValueError, match="its own position"):
        look_at((0.0, 0.0, 1.0), (0.0, 0.0, 1.0))


def test_look_at_straight_down_keeps_image_x_along_base_x() -> None:
    T = look_at((0.5, 0.0, 1.0), (0.5, 0.0, 0.0))
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    u, v, z, inside = project(np.array([[0.6, 0.0, 0.0]]), K, np.linalg.inv(T), SHAPE)
    assert inside[0] and (u[0], v[0]) == (42, 24) and np.isclose(z[0], 1.0)
