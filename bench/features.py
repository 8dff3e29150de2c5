"""Benchmark of the features: candidates per call on a tabletop cloud, by voxel size.

The cloud: a 60 x 60 cm table and six boxes (surface points, 30k in all by default), seen by a
depth camera above it (bench/depth_view.py, for the occlusion feature); candidates
at random orientations with the palm 2 cm behind a random object point, spreads and preshapes
from the planner's defaults. Prints the median time of `compute_features` per setting and the
(candidate, centroid) pairs it handled.

    python bench/features.py [--points 30000] [--candidates 1000] [--repeats 5] [--no-table]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from depth_view import depth_view
from scipy.spatial.transform import Rotation

from stair_grasp.common.voxels import voxel_means
from stair_grasp.grasp_planner import features, occlusion


def _box_surface(rng: np.random.Generator, centre: np.ndarray, half: np.ndarray, n: int):
    p = rng.uniform(-1.0, 1.0, (n, 3)) * half
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = rng.choice([-1.0, 1.0], n) * half[axis]
    return p + centre


def scene(n_points: int, table: bool, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A cloud (n_points, 3) and the object points (for grasp points) of a tabletop."""
    n_table = n_points // 2 if table else 0
    per_box = (n_points - n_table) // 6
    boxes = [
        _box_surface(rng, rng.uniform([0.45, -0.15, 0.03], [0.7, 0.15, 0.03]),
                     rng.uniform(0.02, 0.05, 3), per_box)
        for _ in range(6)
    ]  # fmt: skip
    objects = np.concatenate(boxes)
    plane = np.c_[
        rng.uniform(0.3, 0.9, n_table), rng.uniform(-0.3, 0.3, n_table), np.zeros(n_table)
    ]
    return np.concatenate([plane, objects]), objects


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--candidates", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-table", action="store_true", help="object points only")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    cloud, objects = scene(args.points, not args.no_table, rng)
    m = args.candidates
    T = np.tile(np.eye(4), (m, 1, 1))
    T[:, :3, :3] = Rotation.random(m, random_state=1).as_matrix()
    T[:, :3, 3] = objects[rng.integers(0, len(objects), m)] - 0.02 * T[:, :3, 2]
    spreads = rng.choice([0.0, np.pi / 3], m)
    preshapes = rng.choice([0.35, 0.7, 1.1], m)
    default = features.FEATURE_VOXEL
    table = (0.0, 0.0, 1.0, 0.0)  # the table top is z = 0
    eye, target = np.array([0.2, 0.0, 0.7]), np.array([0.6, 0.0, 0.0])
    views = occlusion.depth_views([depth_view(cloud, eye, target)])
    print(f"{len(cloud)} points ({'no table' if args.no_table else 'with table'}), {m} candidates")
    print(f"{'voxel (m)':>10} {'median (ms)':>12} {'min (ms)':>9} {'pairs':>9}")
    for voxel in (0.01, default, 0.02):
        features.FEATURE_VOXEL = voxel
        # warm the hand-geometry caches
        features.compute_features(cloud, T, spreads, preshapes, table, views)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            features.compute_features(cloud, T, spreads, preshapes, table, views)
            times.append(time.perf_counter() - t0)
        centroids, _ = voxel_means(cloud, features.FEATURE_VOXEL)
        centres = T[:, :3, 3] + features.HAND_CENTRE_DEPTH * T[:, :3, 2]
        pairs = int(features._local_pairs(centres, centroids)[0][-1])
        mark = " (default)" if voxel == default else ""
        print(f"{voxel:>10.3f} {np.median(times) * 1e3:>12.1f} {min(times) * 1e3:>9.1f} "
              f"{pairs:>9}{mark}")  # fmt: skip
    features.FEATURE_VOXEL = default


if __name__ == "__main__":
    main()
