"""Stage 2 of Table 1: hand orientations for each grasp point, as palm rotations (columns x, y, z
in `base`; z the approach, y the closing axis h).

- `uniform`: the paper's sampler, uniform over SO(3) (scipy's Rotation.random: normalised
  Gaussian quaternions, i.e. the Haar measure).
- `informed`: the pruned proposals the paper's conclusion asks for. Each point's neighbourhood
  gives a surface normal (the least-variance axis of the points within `normal_radius`, turned
  toward the camera) and the object's principal axes (within `object_radius`). Approaches: into
  the surface along the normal, straight down, and level from the robot's side; for each, the
  fingers close across the object's narrowest principal direction that lies across the
  approach, or at right angles to it.
  Every proposal is tilted by a small random rotation (`jitter`) so repeats differ.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from stair_grasp.grasp_planner.settings import OrientationParams

UP = np.array([0.0, 0.0, 1.0])
#: Fewest neighbours a local frame is computed from.
_MIN_NEIGHBOURS = 8
#: Proposals per point before repeats: 3 approaches x 2 closing axes.
N_PROPOSALS = 6
#: A principal axis whose part normal to the approach is longer than this can be closed across.
_ACROSS = 0.5


def uniform(n: int, rng: np.random.Generator) -> np.ndarray:
    """n rotations (n, 3, 3) uniform over SO(3)."""
    return np.asarray(Rotation.random(n, random_state=rng).as_matrix()).reshape(n, 3, 3)


def local_frames(
    points: np.ndarray, cloud: cKDTree, radius: float, viewpoints: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes (P, 3, 3), columns by decreasing variance, and variances (P, 3) of the cloud
    points within `radius` of each point (the _MIN_NEIGHBOURS nearest when fewer are).

    The last axis (the normal) is turned toward the nearest viewpoint, or up without any.
    """
    P = len(points)
    lists = cloud.query_ball_point(points, r=radius)
    k = min(_MIN_NEIGHBOURS, cloud.n)
    nearest = cloud.query(points, k=k)[1].reshape(P, k)
    lists = [x if len(x) >= k else list(nearest[p]) for p, x in enumerate(lists)]
    owner = np.repeat(np.arange(P), [len(x) for x in lists])
    nbrs = cloud.data[np.fromiter(itertools.chain.from_iterable(lists), np.int64, len(owner))]
    count = np.bincount(owner, minlength=P)[:, None]
    mean = np.stack([np.bincount(owner, nbrs[:, i], P) for i in range(3)], 1) / count
    d = nbrs - mean[owner]
    outer = (d[:, :, None] * d[:, None, :]).reshape(-1, 9)
    cov = np.stack([np.bincount(owner, outer[:, i], P) for i in range(9)], 1).reshape(P, 3, 3)
    variances, axes = np.linalg.eigh(cov / count[:, :, None])  # ascending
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


def _closing_axes(z: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Per approach z (P, A, 3): the object's narrowest principal axis (of axes (P, 3, 3),
    columns by decreasing variance) that lies mostly across z, made normal to z, (P, A, 3)."""
    u = np.swapaxes(axes, 1, 2)[:, None, ::-1]  # (P, 1, 3 axes narrow first, 3)
    dots = (u * z[:, :, None]).sum(axis=-1)  # (P, A, 3)
    proj = u - dots[..., None] * z[:, :, None]
    norm = np.linalg.norm(proj, axis=-1)  # (P, A, 3)
    first = np.argmax(norm > _ACROSS, axis=-1)  # the narrowest one across (one always is)
    y = np.take_along_axis(proj, first[..., None, None], axis=2)[:, :, 0]
    return np.asarray(y / np.linalg.norm(y, axis=-1, keepdims=True))


def informed(
    points: np.ndarray,
    cloud: cKDTree,
    n: int,
    params: OrientationParams,
    rng: np.random.Generator,
    viewpoints: np.ndarray | None = None,
    objects: cKDTree | None = None,
) -> np.ndarray:
    """n informed rotations per point, (P, n, 3, 3); the normals from the cloud, the principal
    axes from `objects` (e.g. the cloud above the table, thinned; default: the cloud)."""
    P = len(points)
    normals = local_frames(points, cloud, params.normal_radius, viewpoints)[0][:, :, 2]
    axes = local_frames(points, cloud if objects is None else objects, params.object_radius)[0]
    horizontal = points * [1.0, 1.0, 0.0]
    norm = np.linalg.norm(horizontal, axis=1, keepdims=True)
    side = np.where(norm > 1e-6, horizontal / np.maximum(norm, 1e-12), [1.0, 0.0, 0.0])
    approaches = np.stack([-normals, np.broadcast_to(-UP, (P, 3)), side], axis=1)  # (P, 3, 3)
    y = _closing_axes(approaches, axes)  # (P, 3, 3)
    y = np.stack([y, np.cross(approaches, y)], axis=2).reshape(P, N_PROPOSALS, 3)
    z = np.repeat(approaches, 2, axis=1)  # (P, 6, 3)
    base = np.stack([np.cross(y, z), y, z], axis=-1)  # (P, 6, 3, 3)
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
    objects: cKDTree | None = None,
) -> np.ndarray:
    """params.per_point rotations for every point, (P, per_point, 3, 3), by params.mode
    (`objects`: see `informed`)."""
    P, n = len(points), params.per_point
    if params.mode == "uniform":
        n_uniform = n
    elif params.mode == "informed":
        n_uniform = 0
    else:
        n_uniform = round(n * params.uniform_fraction)
    parts = []
    if n - n_uniform:
        parts.append(informed(points, cloud, n - n_uniform, params, rng, viewpoints, objects))
    if n_uniform:
        parts.append(uniform(P * n_uniform, rng).reshape(P, n_uniform, 3, 3))
    return np.concatenate(parts, axis=1)
