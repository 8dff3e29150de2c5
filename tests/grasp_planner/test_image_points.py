"""The 2-D grasp-point classifier: filter bank, depth back-projection, fit/save/load, selection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stair_grasp.grasp_planner import image_points
from stair_grasp.grasp_planner.errors import ModelError
from stair_grasp.grasp_planner.settings import PointParams
from stair_grasp.schemas import CameraView

K = np.array([[300.0, 0.0, 80.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])
# A camera 1 m above the table looking straight down (+z of the camera along -z of base).
T_BASE_CAM = np.array(
    [[0.0, -1.0, 0.0, 0.6], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.9], [0, 0, 0, 1.0]]
)


def scene_view(rng: np.random.Generator, squares: int = 3) -> tuple[CameraView, np.ndarray]:
    """A textured floor with bright squares (the "objects", 10 cm nearer) and their mask."""
    h, w = 120, 160
    image = rng.integers(60, 90, (h, w)).astype(np.uint8)
    depth = np.full((h, w), 1.0, np.float32)
    mask = np.zeros((h, w), bool)
    for _ in range(squares):
        u, v = rng.integers(20, w - 40), rng.integers(20, h - 40)
        image[v : v + 20, u : u + 20] = 220
        depth[v : v + 20, u : u + 20] = 0.9
        mask[v : v + 20, u : u + 20] = True
    return CameraView(name="tof", K=K, T_base_cam=T_BASE_CAM, image=image, depth=depth), mask


def test_response_maps_shape_and_edges() -> None:
    view, mask = scene_view(np.random.default_rng(0), squares=1)
    maps = image_points.response_maps(view.image)
    assert maps.shape == (*view.image.shape, image_points.N_FEATURES)
    v, u = np.argwhere(mask)[0]  # the square's corner: strong edges
    edge = image_points.patch_features(view.image, np.array([[u, v]]))[0]
    flat = image_points.patch_features(view.image, np.array([[5, 5]]))[0]
    assert edge[1] > 3 * flat[1]  # edge magnitude at the finest scale, patch window
    rgb = np.repeat(view.image[..., None], 3, axis=2)
    assert np.allclose(image_points.response_maps(rgb), maps, atol=1e-2)
    with pytest.raises(ValueError, match="uint8"):
        image_points.response_maps(view.image.astype(float))
    with pytest.raises(ValueError, match="outside"):
        image_points.patch_features(view.image, np.array([[500, 5]]))


def test_back_projection_inverts_the_camera() -> None:
    view, _ = scene_view(np.random.default_rng(0))
    pixels = np.array([[80, 60], [10, 100], [150, 5]])
    pts, ok = image_points.back_project(view, pixels)
    assert ok.all()
    cam = (pts - T_BASE_CAM[:3, 3]) @ T_BASE_CAM[:3, :3]  # back into the camera frame
    uv = (cam @ K.T)[:, :2] / cam[:, 2:]
    assert np.allclose(uv, pixels)
    assert np.allclose(pts[0], [0.6, 0.0, 0.9 - view.depth[60, 80]])
    holes = CameraView(
        name="x", K=K, T_base_cam=T_BASE_CAM, image=view.image, depth=np.zeros_like(view.depth)
    )
    assert not image_points.back_project(holes, pixels)[1].any()


@pytest.fixture(scope="module")
def fitted() -> image_points.PointClassifier:
    """A classifier taught that object pixels (bright squares) are good grasp points."""
    rng = np.random.default_rng(1)
    views = [scene_view(rng) for _ in range(4)]

    def lift(point: np.ndarray) -> bool:  # a fake lift test: the objects stand 10 cm up
        return bool(point[2] > -0.05)

    X, y = image_points.training_examples([v for v, _ in views], lift, 300, rng)
    assert X.shape == (len(y), image_points.N_FEATURES) and 0 < y.mean() < 1
    return image_points.fit(X, y)


def test_fit_learns_and_round_trips(fitted: image_points.PointClassifier, tmp_path: Path) -> None:
    clf = fitted
    view, mask = scene_view(np.random.default_rng(5))
    v, u = np.nonzero(np.ones_like(mask))
    pixels = np.stack([u, v], axis=1)[::7]
    p = clf.predict_proba(image_points.patch_features(view.image, pixels))
    truth = mask[pixels[:, 1], pixels[:, 0]]
    assert ((p > 0.5) == truth).mean() > 0.85
    path = tmp_path / "points.skops"
    clf.save(path)
    loaded = image_points.PointClassifier.load(path)
    again = loaded.predict_proba(image_points.patch_features(view.image, pixels))
    assert np.allclose(again, p, rtol=1e-6, atol=1e-9)  # BLAS may sum in another order
    assert np.array_equal(loaded.pipeline[-1].coef_, clf.pipeline[-1].coef_)


def test_load_refuses_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="cannot read"):
        image_points.PointClassifier.load(tmp_path / "missing.skops")
    junk = tmp_path / "junk.skops"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ModelError):
        image_points.PointClassifier.load(junk)


def test_fit_needs_both_classes() -> None:
    X = np.random.default_rng(0).normal(size=(20, image_points.N_FEATURES))
    with pytest.raises(ValueError, match="both"):
        image_points.fit(X, np.ones(20))


def test_image_points_land_on_the_objects(fitted: image_points.PointClassifier) -> None:
    clf = fitted
    view, _ = scene_view(np.random.default_rng(2))
    params = PointParams(count=10, image_stride=4, image_min_separation=6)
    pts, probs = image_points.image_points([view], clf, params)
    assert 0 < len(pts) <= 10 and np.all(np.diff(probs) <= 0)
    assert np.all(pts[:, 2] > -0.05)  # on the squares' tops (z = 0), not the floor (-0.1)
    right = image_points.image_points([view], clf, params, lambda p: p[:, 1] < 0.0)[0]
    assert len(right) and np.all(right[:, 1] < 0.0)  # only where `where` accepts
    no_depth = CameraView(name="x", K=K, T_base_cam=T_BASE_CAM, image=view.image)
    assert len(image_points.image_points([no_depth], clf, params)[0]) == 0


def test_packaged_model_loads_and_scores() -> None:
    clf = image_points.PointClassifier.load()
    view, _ = scene_view(np.random.default_rng(3))
    p = clf.predict_proba(image_points.patch_features(view.image, np.array([[10, 10], [80, 60]])))
    assert p.shape == (2,) and np.all((p >= 0) & (p <= 1))
