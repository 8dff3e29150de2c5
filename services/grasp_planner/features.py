"""Stage 5 of Table 1: the features of a grasp candidate: the paper's 19, from its hand's local
cloud, then those of `grasp_geometry` (the hand and the table, the shape between the fingers),
then `occlusion`'s hand_hidden (how much of the open hand lies where no camera saw empty space).

All computed at once for M candidates (palm poses (M, 4, 4) in `base`, spreads and preshapes (M,)):

Regions (palm frame of conventions.md; h = +y, the closing axis; the "vertical" axis v = +x):
- local: cloud points within LOCAL_RADIUS (10 cm) of the hand centre c, on the approach axis
  HAND_CENTRE_DEPTH in front of the palm (the middle of the space the upright fingers enclose);
- grasp: local points inside the volume the closing fingers sweep (hand_model's grasp region).
  The swept volume reaches past the 10 cm sphere at the open fingertips; like the paper, which
  calls the local region "larger than the hand's grasp", only its part inside the sphere counts;
- edge: local points between the palm surface and the fingertips' reach along the approach,
  0 <= z <= the highest point the fingertips pass while closing from the preshape.

The paper's features (PAPER_FEATURE_NAMES, in order):
- contact (3): the points in each region, as visible surface area in cm^2: the count times the
  cloud's area per point (`_area_per_point`), so a denser sensor barely changes them;
- stability (4): |1/2 - above / (above + below)| along v, counting every point (its sign about c)
  and counting only points strictly outside the hand (beyond the hand's boxes along v), on the
  local and on the edge region. With nothing above or below, the value is 1/2 (no support);
- force (12): principal directions u_i and variances sigma_1 >= sigma_2 >= sigma_3 of the local and
  of the edge region (the SVD of the centred points, taken as the eigen-decomposition of their
  covariance); s_i = |u_i . h| and d_i = ((sigma_1 - sigma_i) / (sigma_1 - sigma_3) - s_i)^2.
  A region of fewer than MIN_SVD_POINTS distinct points has no principal axes: s_i = 1/2 (the
  mean of |u . h| over random directions) and the variance ratios (0, 1/2, 1); an isotropic one
  (sigma_1 - sigma_3 below ISOTROPIC_EPS of sigma_1) takes the middle ratio 1/2.

Speed: the cloud is first reduced to weighted voxel centroids (FEATURE_VOXEL, 1.5 cm); every
count and moment weighs a centroid by its points, so only points near a region's boundary can
be counted on the wrong side of it (by less than a voxel). One cKDTree query finds all
(candidate, centroid) pairs of the local regions; the rest is NumPy over those pairs
(bench/features.py measures it).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from stair_grasp.common.robot import model, params
from stair_grasp.common.voxels import voxel_means
from stair_grasp.grasp_planner import hand_model, occlusion
from stair_grasp.grasp_planner.grasp_geometry import (
    GEOMETRY_FEATURE_NAMES,
    geometry_features,
    table_frame,
)
from stair_grasp.grasp_planner.object_features import OBJECT_FEATURE_NAMES, object_features

FEATURES_VERSION = 3
LOCAL_RADIUS = 0.10
#: The hand centre c: knuckle height plus half the proximal link, on +z of the palm (m).
HAND_CENTRE_DEPTH = params.KNUCKLE_HEIGHT + params.PROXIMAL_LENGTH / 2
#: Voxel of the weighted cloud the features are computed on (m).
FEATURE_VOXEL = 0.015
MIN_SVD_POINTS = 3
ISOTROPIC_EPS = 1e-9
#: Index pairs (a <= b) of the second moments: xx, xy, xz, yy, yz, zz.
_PAIRS = tuple(zip(*np.triu_indices(3), strict=True))
#: No finger reaches farther out along the approach than knuckle plus both links (m).
_FINGER_SPAN = params.KNUCKLE_HEIGHT + params.PROXIMAL_LENGTH + params.DISTAL_LENGTH
#: Proximal angles sampled to find how far out the closing fingertips reach.
_REACH_SAMPLES = 15

_REGIONS = ("local", "edge")
PAPER_FEATURE_NAMES: tuple[str, ...] = (
    "contact_local",
    "contact_grasp",
    "contact_edge",
    *(f"stability_{r}_{c}" for r in _REGIONS for c in ("all", "outside")),
    *(f"force_{r}_{k}{i}" for r in _REGIONS for k in ("s", "d") for i in (1, 2, 3)),
)
#: The features of the cloud about the hand: the paper's, then grasp_geometry's, then occlusion's.
HAND_FEATURE_NAMES: tuple[str, ...] = (
    PAPER_FEATURE_NAMES + GEOMETRY_FEATURE_NAMES + occlusion.OCCLUSION_FEATURE_NAMES
)
#: Every feature computed for a candidate: the hand's, then those of the object it holds
#: (object_features). A model is trained on all or some of them (classifier.py).
FEATURE_NAMES: tuple[str, ...] = HAND_FEATURE_NAMES + OBJECT_FEATURE_NAMES


def compute_features(
    points_base: ArrayLike,
    palm_poses: ArrayLike,
    spreads: ArrayLike,
    preshapes: ArrayLike,
    table_plane: ArrayLike | None,
    views: Sequence[occlusion.DepthView] = (),
    hidden: np.ndarray | None = None,
) -> np.ndarray:
    """Features (M, len(FEATURE_NAMES)) float64, columns FEATURE_NAMES, of M candidates on one
    cloud.

    points_base: (N, 3) cloud in `base` (N may be 0); palm_poses: (M, 4, 4) in `base`;
    spreads, preshapes: (M,) radians; table_plane: (a, b, c, d) in `base`, with ax + by + cz + d
    = 0 on the table, or None (grasp_geometry.table_frame); views: the cameras' depth images
    (occlusion.depth_views; none: hand_hidden is 0); hidden: hand_hidden (M,) if already known,
    as the planner knows it (it drops the hidden candidates first). Raises ValueError on shapes
    or values it cannot use.
    """
    pts, T, spread, preshape = _check(points_base, palm_poses, spreads, preshapes)
    table = table_frame(table_plane, pts)
    m = len(T)
    centroids, counts = voxel_means(pts, FEATURE_VOXEL)
    weights = counts.astype(float)
    area = _area_per_point(weights) * 1e4  # cm^2
    R, origin = T[:, :3, :3], T[:, :3, 3]
    start, idx = _local_pairs(origin + HAND_CENTRE_DEPTH * R[:, :, 2], centroids)
    reach = _reaches(preshape)
    v_lo, v_hi = _vertical_extents(spread, preshape)
    cand = np.repeat(np.arange(m), np.diff(start))
    loc = _in_palm_frames(centroids[idx] - origin[cand], R, cand)
    x, z = loc[:, 0], loc[:, 2]
    edge = (z >= 0.0) & (z <= reach[cand])
    grasp = np.zeros(len(cand), dtype=bool)
    hands, hand_of = np.unique(np.stack([spread, preshape], 1), axis=0, return_inverse=True)
    pair_hand = hand_of.reshape(-1)[cand]
    reachable = (z > 0.0) & (z <= _FINGER_SPAN)  # the grasp region lies within this slab
    for k, (s, p) in enumerate(hands):
        sel = np.flatnonzero((pair_hand == k) & reachable)
        grasp[sel] = hand_model.points_in_grasp_region(loc[sel], float(s), float(p))
    # One weighted histogram per candidate over the pair's categories: region (local only or
    # edge too), in the grasp region or not, side of v = x (+, -, 0) and beyond the hand (+, -, no).
    side = np.where(x > 0.0, 0, np.where(x < 0.0, 1, 2))
    beyond = np.where(x > v_hi[cand], 0, np.where(x < v_lo[cand], 1, 2))
    code = ((cand * 2 + edge) * 2 + grasp) * 9 + side * 3 + beyond
    w = weights[idx]
    hist = np.bincount(code, weights=w, minlength=m * 36).reshape(m, 2, 2, 3, 3)
    by_region = np.stack([hist.sum(axis=1), hist[:, 1]], axis=1)  # (m, local/edge, 2, 3, 3)
    out = np.empty((m, len(PAPER_FEATURE_NAMES)))
    out[:, 0] = area * by_region[:, 0].sum(axis=(1, 2, 3))
    out[:, 1] = area * by_region[:, 0, 1].sum(axis=(1, 2))
    out[:, 2] = area * by_region[:, 1].sum(axis=(1, 2, 3))
    sides, beyonds = by_region.sum(axis=(2, 4)), by_region.sum(axis=(2, 3))
    for r in range(2):
        out[:, 3 + 2 * r] = _imbalance(sides[:, r, 0], sides[:, r, 1])
        out[:, 4 + 2 * r] = _imbalance(beyonds[:, r, 0], beyonds[:, r, 1])
    d = loc - (0.0, 0.0, HAND_CENTRE_DEPTH)
    region = cand * 2 + edge
    basis = (np.ones(len(d)), d[:, 0], d[:, 1], d[:, 2], *(d[:, a] * d[:, b] for a, b in _PAIRS))
    sums = np.stack([np.bincount(region, weights=w * q, minlength=2 * m) for q in basis], 1)
    sums = sums.reshape(m, 2, 10)
    moments = np.stack([sums.sum(axis=1), sums[:, 1]], axis=1)
    distinct = np.bincount(region, minlength=2 * m).reshape(m, 2)
    distinct[:, 0] += distinct[:, 1]
    for r in range(2):
        out[:, 7 + 6 * r : 13 + 6 * r] = _force(moments[:, r], distinct[:, r])
    heights = centroids @ table[0] + table[1]
    pairs = (cand, idx, loc, w, grasp)
    hand = geometry_features(T, spread, preshape, reach, table, pairs, heights, area)
    if hidden is None:
        hidden = occlusion.hand_hidden(T, spread, preshape, views)
    elif np.shape(hidden) != (m,):
        raise ValueError(f"hidden must be one value per candidate ({m}), got {np.shape(hidden)}")
    held = object_features(pts, origin + HAND_CENTRE_DEPTH * R[:, :, 2], table)
    return np.concatenate([out, hand, hidden[:, None], held], axis=1)


def _in_palm_frames(d: np.ndarray, R: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """Offsets d (P, 3) in `base`, each expressed in the palm frame of its candidate."""
    out = np.empty_like(d)
    for col in range(3):
        out[:, col] = sum(d[:, k] * R[:, k, col][cand] for k in range(3))
    return out


def _check(
    points: ArrayLike, poses: ArrayLike, spreads: ArrayLike, preshapes: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"points must be finite with shape (N, 3), got {pts.shape}")
    T = np.asarray(poses, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"palm poses must be finite with shape (M, 4, 4), got {T.shape}")
    R = T[:, :3, :3]
    if not np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-6):
        raise ValueError("palm pose rotations must be orthonormal")
    s = np.asarray(spreads, dtype=float).reshape(-1)
    p = np.asarray(preshapes, dtype=float).reshape(-1)
    if len(s) != len(T) or len(p) != len(T):
        raise ValueError(f"need one spread and preshape per pose: {len(T)}, {len(s)}, {len(p)}")
    if not np.all((s >= params.SPREAD_RANGE[0]) & (s <= params.SPREAD_RANGE[1])):
        raise ValueError(f"spreads must be in {params.SPREAD_RANGE}")
    if not np.all((p >= params.PRESHAPE_RANGE[0]) & (p <= params.PRESHAPE_RANGE[1])):
        raise ValueError(f"preshapes must be in {params.PRESHAPE_RANGE}")
    return pts, T, s, p


def _area_per_point(counts: np.ndarray) -> float:
    """Surface area each point stands for (m^2): the occupied voxels' faces over the points.

    Right for a surface flat at voxel scale, lying along the grid, sampled denser than it. The
    part-filled voxels at a surface's borders, and tilted surfaces (which cross more voxels),
    read larger; a cloud sparser than the grid has one point per voxel, each counting one face.
    """
    return len(counts) * FEATURE_VOXEL**2 / counts.sum() if len(counts) else 0.0


def _local_pairs(centres: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The centroids within LOCAL_RADIUS of each centre, grouped by centre: centre i has
    indices[start[i]:start[i + 1]]."""
    if len(centroids) == 0:
        return np.zeros(len(centres) + 1, np.intp), np.zeros(0, np.intp)
    pairs = cKDTree(centres).sparse_distance_matrix(
        cKDTree(centroids), LOCAL_RADIUS, output_type="ndarray"
    )
    cand = pairs["i"]
    # a stable sort of 16-bit keys is a radix sort: linear in the number of pairs
    keys = cand.astype(np.uint16) if len(centres) <= 1 << 16 else cand
    order = np.argsort(keys, kind="stable")
    start = np.zeros(len(centres) + 1, np.intp)
    np.cumsum(np.bincount(cand, minlength=len(centres)), out=start[1:])
    return start, pairs["j"][order].astype(np.intp)


@lru_cache(maxsize=256)
def _reach(preshape: float) -> float:
    angles = np.linspace(preshape, params.PRESHAPE_RANGE[1], _REACH_SAMPLES)
    return max(hand_model.fingertip_reach(float(a)) for a in angles)


def _reaches(preshape: np.ndarray) -> np.ndarray:
    """Per candidate, the highest point (palm z) the fingertips pass while closing."""
    return np.array([_reach(float(p)) for p in preshape])


@lru_cache(maxsize=1024)
def _vertical_extent(spread: float, preshape: float) -> tuple[float, float]:
    poses, half = hand_model.box_poses(spread, preshape), hand_model.box_half_extents()
    signs = model.BOX_CORNER_SIGNS
    corners = np.einsum("kij,kcj->kci", poses[:, :3, :3], signs[None] * half[:, None])
    xs = corners[..., 0] + poses[:, None, 0, 3]
    return float(xs.min()), float(xs.max())


def _vertical_extents(spread: np.ndarray, preshape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate, the open hand's extent (lowest, highest) along v = palm x."""
    ext = np.array(
        [_vertical_extent(float(s), float(p)) for s, p in zip(spread, preshape, strict=True)]
    ).reshape(-1, 2)
    return ext[:, 0], ext[:, 1]


def _imbalance(above: np.ndarray, below: np.ndarray) -> np.ndarray:
    """|1/2 - above / (above + below)|, and 1/2 where both are 0."""
    n = np.asarray(above + below, dtype=float)
    share = np.divide(above, n, out=np.zeros_like(n), where=n > 0)
    return np.asarray(np.abs(0.5 - share))


def _force(moments: np.ndarray, distinct: np.ndarray) -> np.ndarray:
    """(s_1, s_2, s_3, d_1, d_2, d_3) per candidate (M, 6) from region moments (M, 10)."""
    n = np.maximum(moments[:, 0], 1e-300)
    mean = moments[:, 1:4] / n[:, None]
    cov = np.empty((len(n), 3, 3))
    for k, (a, b) in enumerate(_PAIRS):
        cov[:, a, b] = cov[:, b, a] = moments[:, 4 + k] / n - mean[:, a] * mean[:, b]
    variances, axes = np.linalg.eigh(cov)  # ascending: sigma_3, sigma_2, sigma_1
    variances, axes = variances[:, ::-1], axes[:, :, ::-1]
    s = np.abs(axes[:, 1, :])  # |u_i . h| with h = +y of the palm frame
    gap = variances[:, 0] - variances[:, 2]
    isotropic = gap <= ISOTROPIC_EPS * np.maximum(np.abs(variances[:, 0]), 1e-300)
    ratio = (variances[:, [0]] - variances) / np.where(isotropic, 1.0, gap)[:, None]
    ratio[isotropic] = (0.0, 0.5, 1.0)
    few = distinct < MIN_SVD_POINTS
    s[few] = 0.5
    ratio[few] = (0.0, 0.5, 1.0)
    return np.concatenate([s, (ratio - s) ** 2], axis=1)
