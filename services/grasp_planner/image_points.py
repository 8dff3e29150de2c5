"""Stages 1-2 of Table 1: the 2-D grasp-point classifier and its 3-D points.

After Saxena et al. (the paper's refs 5-7): each image patch is described by filter-bank
responses at several scales (OpenCV: Gaussian-smoothed intensity, edge strength, four oriented
edge filters, a Laplacian for texture), each averaged over the patch and over a wider context
window; a scikit-learn pipeline (scaling + logistic regression) gives the probability that the
patch's pixel is a good grasp point. The registered depth turns kept pixels into points in `base`.

Training data come from views whose pixels are labelled by lift tests: the caller passes
`lift(point) -> bool`, so this module needs no simulator (the offline laboratory's
`lab/image_point_training.py` wraps the simulator's lift tester). The fitted model is
stored with skops (no pickle) and loaded only with scikit-learn/numpy types.

The packaged point_classifier.skops is `fit(*simulated_training_set(40, 160, 0))` (of
`lab.image_point_training`): 6400 pixels of 40 scenes, 4.1 % of them lifted. Fitted on the
first 30 scenes, on the last 10 it has a ROC AUC of 0.77, and 14 % of its top 5 % of pixels
lift (5.0 % of all). On six perceived scenes (4 single, 2 clutter; seeds from 70000), 7 of its
33 points above the table lifted with one of the 18 test grasps, against 7 of 60 points sampled
from the cloud: a weak but real signal, so the pipeline takes at most half its grasp points
from images, the rest sampled.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler

from stair_grasp.grasp_planner.errors import ModelError
from stair_grasp.grasp_planner.settings import PointParams
from stair_grasp.schemas import CameraView

#: Gaussian scales (pixels) of the filter bank.
SCALES = (1.0, 2.0, 4.0)
#: Patch and context window sizes (pixels) over which the responses are averaged.
PATCH = 9
CONTEXT = 27
#: Per scale: intensity, edge magnitude, 4 oriented edges, |Laplacian|; per window.
N_FEATURES = len(SCALES) * 7 * 2
PACKAGED_MODEL = "point_classifier.skops"
_TRUSTED_PREFIXES = ("sklearn.", "numpy.")


def response_maps(image: np.ndarray) -> np.ndarray:
    """Filter-bank responses (H, W, N_FEATURES) of an 8-bit intensity or RGB image."""
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"expected a uint8 (H, W) or (H, W, 3) image, got {img.dtype} {img.shape}")
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    gray = gray.astype(np.float32) / 255.0
    maps = []
    for sigma in SCALES:
        g = cv2.GaussianBlur(gray, (0, 0), sigma)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
        diag, anti = (gx + gy) * np.float32(0.5**0.5), (gx - gy) * np.float32(0.5**0.5)
        lap = cv2.Laplacian(g, cv2.CV_32F, ksize=3)
        mag = cv2.magnitude(gx, gy)
        maps += [g, mag, np.abs(gx), np.abs(gy), np.abs(diag), np.abs(anti), np.abs(lap)]
    stack = np.stack(maps, axis=-1)
    pooled = [cv2.blur(stack[..., i], (w, w)) for w in (PATCH, CONTEXT) for i in range(len(maps))]
    return np.stack(pooled, axis=-1)


def patch_features(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Features (P, N_FEATURES) of the patches centred on pixels (P, 2) given as (u, v)."""
    maps = response_maps(image)
    uv = np.asarray(pixels, dtype=int).reshape(-1, 2)
    h, w = maps.shape[:2]
    if len(uv) and (uv.min() < 0 or uv[:, 0].max() >= w or uv[:, 1].max() >= h):
        raise ValueError("pixels outside the image")
    return np.asarray(maps[uv[:, 1], uv[:, 0]], dtype=float)


def back_project(view: CameraView, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (Q, 3) in `base` of the pixels (P, 2) with valid depth, and the mask (P,) of them."""
    if view.depth is None:
        return np.zeros((0, 3)), np.zeros(len(pixels), bool)
    uv = np.asarray(pixels, dtype=int).reshape(-1, 2)
    z = np.asarray(view.depth, float)[uv[:, 1], uv[:, 0]]
    ok = np.isfinite(z) & (z > 0)
    K = np.asarray(view.K, float)
    x = (uv[ok, 0] - K[0, 2]) * z[ok] / K[0, 0]
    y = (uv[ok, 1] - K[1, 2]) * z[ok] / K[1, 1]
    cam = np.stack([x, y, z[ok]], axis=1)
    T = np.asarray(view.T_base_cam, float)
    return cam @ T[:3, :3].T + T[:3, 3], ok


class PointClassifier:
    """The 2-D grasp-point classifier: `predict_proba(features (P, N_FEATURES)) -> (P,)`."""

    def __init__(self, pipeline: Pipeline) -> None:
        self.pipeline = pipeline

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        X = np.asarray(features, dtype=float)
        if X.ndim != 2 or X.shape[1] != N_FEATURES or not np.all(np.isfinite(X)):
            raise ValueError(f"features must be finite (P, {N_FEATURES}), got {X.shape}")
        return np.asarray(self.pipeline.predict_proba(X)[:, 1])

    def save(self, path: str | Path) -> None:
        import skops.io as sio

        sio.dump(self.pipeline, path)

    @classmethod
    def load(cls, path: str | Path | None = None) -> PointClassifier:
        """The model at `path`, or the packaged one; only scikit-learn/numpy types are trusted."""
        import skops.io as sio

        if path is None:
            ref = resources.files("stair_grasp.grasp_planner").joinpath(PACKAGED_MODEL)
            if not ref.is_file():
                raise ModelError(f"the packaged {PACKAGED_MODEL} is missing")
            data = ref.read_bytes()
        else:
            try:
                data = Path(path).read_bytes()
            except OSError as exc:
                raise ModelError(f"cannot read the grasp-point model {path}: {exc}") from None
        try:
            untrusted = sio.get_untrusted_types(data=data)
            bad = [t for t in untrusted if not t.startswith(_TRUSTED_PREFIXES)]
            if bad:
                raise ModelError(f"grasp-point model holds types outside scikit-learn: {bad}")
            pipeline = sio.loads(data, trusted=untrusted)
        except ModelError:
            raise
        except Exception as exc:  # skops raises many kinds on a corrupt file
            raise ModelError(f"cannot load the grasp-point model: {exc}") from None
        if not isinstance(pipeline, Pipeline) or pipeline.n_features_in_ != N_FEATURES:
            raise ModelError(f"the grasp-point model does not take {N_FEATURES} features")
        return cls(pipeline)


def fit(features: np.ndarray, labels: np.ndarray, C: float = 1.0) -> PointClassifier:
    """Fit the classifier on features (N, N_FEATURES) and 0/1 labels (N,); both classes needed."""
    X, y = np.asarray(features, float), np.asarray(labels).astype(int)
    if X.ndim != 2 or X.shape[1] != N_FEATURES or y.shape != (len(X),):
        raise ValueError(f"expected features (N, {N_FEATURES}) and labels (N,)")
    if len(np.unique(y)) != 2:
        raise ValueError("training needs both good and bad grasp points")
    pipeline = make_pipeline(
        StandardScaler(), LogisticRegression(C=C, class_weight="balanced", max_iter=2000)
    )
    return PointClassifier(pipeline.fit(X, y))


def training_examples(
    views: Sequence[CameraView],
    lift: Callable[[np.ndarray], bool],
    per_view: int,
    rng: np.random.Generator,
    focus: Callable[[np.ndarray], np.ndarray] | None = None,
    focus_share: float = 0.75,
) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, N_FEATURES) and lift-test labels (N,) of pixels sampled in simulated views.

    Pixels are drawn among those with depth; with `focus` (points (P, 3) -> mask (P,), e.g.
    "above the table"), `focus_share` of them among the pixels it selects. `lift(point)` says
    whether a grasp at that point in `base` lifted the object.
    """
    feats, labels = [], []
    for view in views:
        if view.image is None or view.depth is None:
            continue
        v, u = np.nonzero(np.asarray(view.depth) > 0)
        if len(u) == 0:
            continue
        pool = np.stack([u, v], axis=1)
        n_focus = 0
        pick = np.zeros(0, int)
        if focus is not None:
            inside = np.flatnonzero(focus(back_project(view, pool)[0]))
            n_focus = min(len(inside), round(per_view * focus_share))
            pick = rng.choice(inside, size=n_focus, replace=False)
        rest = rng.choice(len(pool), size=min(per_view - n_focus, len(pool)), replace=False)
        pixels = pool[np.concatenate([pick, rest])]
        points, ok = back_project(view, pixels)
        feats.append(patch_features(view.image, pixels[ok]))
        labels.append(np.array([bool(lift(p)) for p in points]))
    if not feats:
        raise ValueError("no view had both an image and a depth map")
    return np.concatenate(feats), np.concatenate(labels)


def image_points(
    views: Sequence[CameraView],
    classifier: PointClassifier,
    params: PointParams,
    where: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Grasp points (Q, 3) in `base` the classifier likes best, with their probabilities (Q,).

    Patches on a grid of `image_stride` pixels with valid depth (and whose points `where`
    (P, 3) -> mask (P,) accepts, e.g. above the table and within reach) are scored; the best
    are kept greedily at least `image_min_separation` pixels apart, `params.count` in all.
    """
    points, probs = [], []
    for view in views:
        if view.image is None or view.depth is None:
            continue
        h, w = view.depth.shape
        s = params.image_stride
        gv, gu = np.mgrid[s // 2 : h : s, s // 2 : w : s]
        grid = np.stack([gu.ravel(), gv.ravel()], axis=1)
        pts, ok = back_project(view, grid)
        grid = grid[ok]
        if where is not None and len(pts):
            accepted = np.asarray(where(pts), bool)
            grid, pts = grid[accepted], pts[accepted]
        if len(grid) == 0:
            continue
        p = classifier.predict_proba(patch_features(view.image, grid))
        keep = _separated(grid, p, params.image_min_separation, params.count)
        keep = keep[p[keep] >= params.image_min_probability]
        points.append(pts[keep])
        probs.append(p[keep])
    if not points:
        return np.zeros((0, 3)), np.zeros(0)
    pts, pr = np.concatenate(points), np.concatenate(probs)
    best = np.argsort(-pr)[: params.count]
    return pts[best], pr[best]


def _separated(pixels: np.ndarray, scores: np.ndarray, gap: int, limit: int) -> np.ndarray:
    """Indices of the best-scored pixels, greedily at least `gap` apart (Chebyshev distance)."""
    chosen: list[int] = []
    taken = np.zeros(len(pixels), bool)
    for i in np.argsort(-scores):
        if taken[i]:
            continue
        chosen.append(int(i))
        if len(chosen) == limit:
            break
        taken |= np.abs(pixels - pixels[i]).max(axis=1) < gap
    return np.array(chosen, dtype=int)
