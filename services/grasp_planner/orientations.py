"""Stage 2 of Table 1: hand orientations for each grasp point, as palm rotations (columns x, y, z
in `base`; z the approach, y the closing axis h).

- `uniform`: the paper's sampler, uniform over SO(3) (scipy's Rotation.random: normalised
  Gaussian quaternions, i.e. the Haar measure).
- `informed`: the pruned proposals the paper's conclusion asks for. Each point's neighbourhood
  gives a surface normal (the least-variance axis of the points within `normal_radius`, turned
  toward the camera) and the object's principal axes (within `object_radius`). Approaches: into
  the surface along the normal, straight down, and level from the robot's side; for each, the
  fingers close across the object's narrowest principal direction or across the next one.
  Every proposal is tilted by a small random rotation (`jitter`) so repeats differ.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from stair_grasp.grasp_planner.settings import OrientationParams

UP = np.array([0.0, 0.0, 1.0])
#: Nearest neighbours looked at per point for its local frame (the radius then trims them).
_NEIGHBOURS = 48
#: Proposals per point before repeats: 3 approaches x 2 closing axes.
N_PROPOSALS = 6


def uniform(n: int, rng: np.random.Generator) -> np.ndarray:
    """n rotations (n, 3, 3) uniform over SO(3)."""
    return np.asarray(Rotation.random(n, random_state=rng).as_matrix()).reshape(n, 3, 3)


def local_frames(
    points: np.ndarray, cloud: cKDTree, radius: float, viewpoints: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes (P, 3, 3), columns by decreasing variance, and variances (P, 3) of the cloud
    points within `radius` of each point (at least the 4 nearest are used).

    The last axis (the normal) is turned toward the nearest viewpoint, or up without any.
    """
    k = min(_NEIGHBOURS, cloud.n)
    dist, idx = cloud.query(points, k=k)
    dist, idx = dist.reshape(len(points), k), idx.reshape(len(points), k)
    weight = (dist <= radius).astype(float)
    weight[:, : min(4, k)] = 1.0
    nbrs = cloud.data[idx]  # (P, k, 3)
    w = weight / weight.sum(axis=1, keepdims=True)
    mean = np.einsum("pk,pki->pi", w, nbrs)
    centred = nbrs - mean[:, None]
    cov = np.einsum("pk,pki,pkj->pij", w, centred, centred)
    variances, axes = np.linalg.eigh(cov)  # ascending
    axes, variances = axes[:, :, ::-1], variances[:, ::-1]
    normal = axes[:, :, 2]
    if viewpoints is not None and len(viewpoints):
        vp = viewpoints[cKDTree(viewpoints).query(points)[1]]
        toward = vp - points
    else:
        toward = np.broadcast_to(UP, points.shape)
    flip = np.einsum("pi,pi->p", normal, toward) < 0
    axes[flip, :, 2] *= -1
    return axes, variances


def _frame(z: np.ndarray, y_hint: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) with columns (y x z, y, z): z given, y the hint made normal to z."""
    y = y_hint - np.einsum("...i,...i->...", y_hint, z)[..., None] * z
    norm = np.linalg.norm(y, axis=-1, keepdims=True)
    alt = fallback - np.einsum("...i,...i->...", fallback, z)[..., None] * z
    y = np.where(norm > 1e-6, y / np.maximum(norm, 1e-12), alt)
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def informed(
    points: np.ndarray,
    cloud: cKDTree,
    n: int,
    params: OrientationParams,
    rng: np.random.Generator,
    viewpoints: np.ndarray | None = None,
) -> np.ndarray:
    """n informed rotations per point, (P, n, 3, 3)."""
    P = len(points)
    normals = local_frames(points, cloud, params.normal_radius, viewpoints)[0][:, :, 2]
    axes = local_frames(points, cloud, params.object_radius, viewpoints)[0]
    horizontal = points * [1.0, 1.0, 0.0]
    norm = np.linalg.norm(horizontal, axis=1, keepdims=True)
    side = np.where(norm > 1e-6, horizontal / np.maximum(norm, 1e-12), [1.0, 0.0, 0.0])
    approaches = np.stack([-normals, np.broadcast_to(-UP, (P, 3)), side], axis=1)  # (P, 3, 3)
    narrow, middle = axes[:, :, 2], axes[:, :, 1]
    closing = np.stack([narrow, middle], axis=1)  # (P, 2, 3)
    z = np.repeat(approaches, 2, axis=1)  # (P, 6, 3)
    y = np.tile(closing, (1, 3, 1))
    fallback = np.tile(np.stack([middle, axes[:, :, 0]], axis=1), (1, 3, 1))
    base = _frame(z, y, fallback)  # (P, 6, 3, 3)
    order = np.arange(n) % N_PROPOSALS
    rotations = base[:, order]
    if params.jitter > 0:
        tilt = rng.normal(scale=params.jitter, size=(P * n, 3))
        tilt[: P * min(n, N_PROPOSALS)] = 0.0  # the first round is the proposals themselves
        tilt = tilt.reshape(n, P, 3).transpose(1, 0, 2).reshape(-1, 3)
        R = Rotation.from_rotvec(tilt).as_matrix().reshape(P, n, 3, 3)
        rotations = rotations @ R
    return np.asarray(rotations)


def sample(
    points: np.ndarray,
    cloud: cKDTree,
    params: OrientationParams,
    rng: np.random.Generator,
    viewpoints: np.ndarray | None = None,
) -> np.ndarray:
    """params.per_point rotations for every point, (P, per_point, 3, 3), by params.mode."""
    P, n = len(points), params.per_point
    if params.mode == "uniform":
        n_uniform = n
    elif params.mode == "informed":
        n_uniform = 0
    else:
        n_uniform = round(n * params.uniform_fraction)
    parts = []
    if n - n_uniform:
        parts.append(informed(points, cloud, n - n_uniform, params, rng, viewpoints))
    if n_uniform:
        parts.append(uniform(P * n_uniform, rng).reshape(P, n_uniform, 3, 3))
    return np.concatenate(parts, axis=1)
