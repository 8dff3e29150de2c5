"""The shared pinhole projection (common/imaging.py)."""

from __future__ import annotations

import numpy as np

from stair_grasp.common.imaging import project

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
