"""Orientation samplers: uniform over SO(3), and informed proposals from the local surface."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial import cKDTree

from stair_grasp.grasp_planner import orientations
from stair_grasp.grasp_planner.settings import OrientationParams


def grid(x: tuple[float, float], y: tuple[float, float], z: float, step=0.004) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(*x, step), np.arange(*y, step))
    return np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]


def is_rotation(R: np.ndarray) -> bool:
    eye = np.broadcast_to(np.eye(3), R.shape)
    return np.allclose(R @ np.swapaxes(R, -1, -2), eye, atol=1e-9) and np.allclose(
        np.linalg.det(R), 1.0
    )


def test_uniform_is_haar() -> None:
    R = orientations.uniform(20000, np.random.default_rng(0))
    assert R.shape == (20000, 3, 3) and is_rotation(R)
    # The Haar measure: E[R] = 0, and every column is uniform on the sphere, so each of its
    # components is uniform on [-1, 1] (Archimedes).
    assert np.abs(R.mean(axis=0)).max() < 0.02
    for col in range(3):
        assert stats.kstest(R[:, 2, col], "uniform", args=(-1, 2)).pvalue > 0.01


def test_normals_face_the_viewpoint() -> None:
    plane = grid((0.4, 0.6), (-0.1, 0.1), 0.0)
    tree = cKDTree(plane)
    axes, var = orientations.local_frames(plane[:5], tree, 0.02, np.array([[0.5, 0.0, 1.0]]))
    assert np.allclose(axes[:, :, 2], [0, 0, 1], atol=1e-6)
    below = orientations.local_frames(plane[:5], tree, 0.02, np.array([[0.5, 0.0, -1.0]]))[0]
    assert np.allclose(below[:, :, 2], [0, 0, -1], atol=1e-6)
    assert np.all(var[:, 0] >= var[:, 1]) and np.all(var[:, 1] >= var[:, 2])


def test_informed_proposals_approach_the_surface_and_close_across_the_narrow_side() -> None:
    # The top of a bar 20 cm long along x and 4 cm wide along y, seen from above.
    bar = grid((0.4, 0.6), (-0.02, 0.02), 0.05, step=0.003)
    tree = cKDTree(bar)
    point = np.array([[0.5, 0.0, 0.05]])
    params = OrientationParams(jitter=0.0, object_radius=0.08)
    R = orientations.informed(point, tree, 6, params, np.random.default_rng(0), None)
    assert R.shape == (1, 6, 3, 3) and is_rotation(R)
    z, y = R[0, :, :, 2], R[0, :, :, 1]
    assert np.allclose(z[0], [0, 0, -1], atol=1e-6)  # into the surface along its normal
    assert np.allclose(z[2], [0, 0, -1], atol=1e-6)  # straight down
    assert np.allclose(z[4], [1, 0, 0], atol=1e-6)  # level, from the robot's side
    # The narrowest in-plane direction of the bar is y; the fingers close along it.
    assert abs(y[0] @ [0, 1, 0]) > 0.99


def test_jitter_keeps_first_round_and_varies_repeats() -> None:
    bar = grid((0.4, 0.6), (-0.02, 0.02), 0.05)
    params = OrientationParams(jitter=0.2)
    R = orientations.informed(bar[:3], cKDTree(bar), 12, params, np.random.default_rng(1), None)
    exact = orientations.informed(
        bar[:3], cKDTree(bar), 6, OrientationParams(jitter=0.0), np.random.default_rng(1), None
    )
    assert np.allclose(R[:, :6], exact)
    assert not np.allclose(R[:, 6:], exact)
    assert is_rotation(R)


@pytest.mark.parametrize(
    ("mode", "fraction"), [("uniform", 0.5), ("informed", 0.5), ("mixed", 0.25)]
)
def test_sample_modes(mode: str, fraction: float) -> None:
    cloud = grid((0.4, 0.6), (-0.1, 0.1), 0.0)
    params = OrientationParams(per_point=8, mode=mode, uniform_fraction=fraction)
    R = orientations.sample(cloud[:4], cKDTree(cloud), params, np.random.default_rng(0))
    assert R.shape == (4, 8, 3, 3) and is_rotation(R)
    down = np.isclose(R[:, :, 2, 2], -1.0, atol=1e-6).sum(axis=1)
    if mode == "uniform":
        assert down.max() == 0
    else:
        assert down.min() >= 2  # the normal and the top-down proposals
