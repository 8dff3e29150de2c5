"""Grasp planner benchmark: per-stage time for a 30k-point fused cloud and 1000 candidates.

The cloud: a table top and five objects (boxes, a cylinder, a ball) as a fused cloud sees them
(surfaces, not the parts resting on the table), 30,000 points in all, with the table plane and
a depth view (bench/depth_view.py) as perception's Scene carries them. The planner runs the
paper's pipeline with each orientation sampler (uniform over SO(3), informed, mixed); per stage
the median of `--repeats` runs (wall time), the candidates that survive each check, candidates
per second (1000 / the time of stages 2-6), the process's CPU time for the whole plan (which
other work on the machine does not inflate) and the classifier's best and mean score of the
survivors.

    python bench/planner.py [--repeats 3] [--hand-only] [--profile 25] [--no-table-plane|--bare]
                            [--pinches]

--pinches: the planner offers pinches too (as the executive asks), and a marker lies flat on the
table among the objects (its 1000 points from the table's share), so that there are some.

--profile N: after the table, the N functions with the most own time over the runs of the
mixed sampler (cProfile), to see where a stage spends it.

Target (the issue): candidates + IK + collision + features + scoring <= 100 ms on 2 cores.
"""

from __future__ import annotations

import argparse
import cProfile
import logging
import pstats
import time
from dataclasses import replace
from typing import Any

import numpy as np
from depth_view import depth_view
from numpy.typing import ArrayLike

from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.pipeline import STAGES, Planner
from stair_grasp.grasp_planner.scene_input import SceneInput
from stair_grasp.grasp_planner.settings import PlannerSettings

TABLE_Z = -0.10
N_POINTS = 30_000
TIMED = ("orientations", "ik", "fingers", "features", "score")


def _box(rng: np.random.Generator, centre: ArrayLike, half: ArrayLike, n: int) -> np.ndarray:
    """n points on the faces of an axis-aligned box above the table (no bottom face)."""
    h = np.asarray(half, float)
    areas = np.array([h[1] * h[2]] * 2 + [h[0] * h[2]] * 2 + [h[0] * h[1]])
    face = rng.choice(5, size=n, p=areas / areas.sum())
    p = rng.uniform(-1, 1, (n, 3)) * h
    axis = np.array([0, 0, 1, 1, 2])[face]
    sign = np.array([-1, 1, -1, 1, 1])[face]
    p[np.arange(n), axis] = sign * h[axis]
    return np.asarray(p + centre)


def _cylinder(
    rng: np.random.Generator, centre: ArrayLike, radius: float, height: float, n: int
) -> np.ndarray:
    t = rng.uniform(0, 2 * np.pi, n)
    side = np.c_[radius * np.cos(t), radius * np.sin(t), rng.uniform(0, height, n)]
    k = n // 5
    r = radius * np.sqrt(rng.uniform(0, 1, k))
    side[:k] = np.c_[r * np.cos(t[:k]), r * np.sin(t[:k]), np.full(k, height)]
    return np.asarray(side + centre)


def _ball(rng: np.random.Generator, centre: ArrayLike, radius: float, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return np.asarray(centre + radius * v / np.linalg.norm(v, axis=1, keepdims=True))


def _lying_rod(rng: np.random.Generator, centre: ArrayLike, radius: float, length: float,
               n: int) -> np.ndarray:  # fmt: skip
    """n points on the upper half of a rod lying on the table along x (a marker)."""
    t, a = rng.uniform(-length / 2, length / 2, n), rng.uniform(0, np.pi, n)
    return np.asarray(centre + np.c_[t, radius * np.cos(a), radius * (1 + np.sin(a))])


def fused_cloud(seed: int = 0, marker: bool = False) -> np.ndarray:
    """30,000 points: a table top and five objects on it (six with a marker lying flat), in
    `base`."""
    rng = np.random.default_rng(seed)
    z = TABLE_Z
    objects = [
        *([_lying_rod(rng, [0.75, -0.08, z], 0.009, 0.14, 1000)] if marker else []),
        _box(rng, [0.55, -0.15, z + 0.05], [0.03, 0.03, 0.05], 2000),
        _box(rng, [0.70, 0.10, z + 0.02], [0.10, 0.07, 0.02], 2500),
        _box(rng, [0.45, 0.20, z + 0.04], [0.02, 0.08, 0.04], 1500),
        _cylinder(rng, [0.62, -0.02, z], 0.035, 0.12, 2000),
        _ball(rng, [0.80, -0.20, z + 0.04], 0.04, 1500),
    ]
    n_table = N_POINTS - sum(len(o) for o in objects)
    table = np.c_[rng.uniform(0.3, 1.0, n_table), rng.uniform(-0.45, 0.45, n_table)]
    table = np.c_[table, z + rng.normal(0, 0.001, n_table)]
    return np.concatenate([table, *objects]).astype(np.float32)


def _scorer() -> tuple[Any, str]:
    """The packaged grasp classifier, or (if it is missing) a stand-in of the same cost."""
    from stair_grasp.grasp_planner.classifier import GraspClassifier
    from stair_grasp.grasp_planner.errors import ModelError

    try:
        return GraspClassifier.load(), "packaged grasp classifier"
    except ModelError as exc:
        from sklearn.linear_model import LogisticRegression

        X = np.random.default_rng(0).normal(size=(200, len(FEATURE_NAMES)))
        model = LogisticRegression().fit(X, X[:, 1] > 0)

        class StandIn:
            def predict_proba(self, f: np.ndarray) -> np.ndarray:
                return np.asarray(model.predict_proba(f)[:, 1])

        return StandIn(), f"stand-in logistic model ({exc})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--hand-only", action="store_true")
    parser.add_argument("--profile", type=int, default=0, metavar="N")
    parser.add_argument("--sort", default="tottime", help="the profile's order (cProfile's keys)")
    parser.add_argument(
        "--no-table-plane",
        action="store_true",
        help="give no table plane (as a .npz of conventions.md): stage 1 then fits it",
    )
    parser.add_argument(
        "--pinches", action="store_true", help="pinches too, with a marker lying flat to pinch"
    )
    parser.add_argument(
        "--bare",
        action="store_true",
        help="give the points alone (as a .ply): the planner also estimates the viewpoint "
        "(stage 2) and renders the depth view from the cloud (stage 5)",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    plane = None if args.no_table_plane else np.array([0.0, 0.0, 1.0, -TABLE_Z])
    cloud, eye = fused_cloud(marker=args.pinches), np.array([-0.15, 0.0, 0.62])
    view = depth_view(cloud, eye, np.array([0.6, 0.0, TABLE_Z]))
    scene = SceneInput(points=cloud, viewpoints=eye[None], views=(view,), table_plane=plane)
    if args.bare:
        scene = SceneInput(points=cloud)
    scorer, scorer_name = _scorer()
    print(
        f"cloud {len(scene.points)} points; scorer: {scorer_name}; "
        f"{'hand only' if args.hand_only else 'with arm IK'}"
        f"{'; pinches' if args.pinches else ''}; median of {args.repeats}"
    )
    header = f"{'sampler':>9} " + " ".join(f"{s:>12}" for s in STAGES) + f" {'2-6 total':>10}"
    header += f" {'cand/s':>8} {'cpu':>8} {'ik':>5} {'free':>5} {'best':>5} {'mean':>5}"
    print(header)
    for mode in ("uniform", "informed", "mixed"):
        s = PlannerSettings()
        s = replace(
            s,
            points=replace(s.points, count=50, use_images=False),
            orientations=replace(s.orientations, per_point=20, mode=mode),
            max_candidates=1000,
        )
        planner = Planner(s, scorer=scorer)
        profile = cProfile.Profile() if args.profile and mode == "mixed" else None
        runs = []
        for r in range(args.repeats):
            planner.settings = replace(s, seed=r)
            t0 = time.process_time()
            if profile is not None:
                profile.enable()
            result = planner.plan(scene, hand_only=args.hand_only, top_k=1000, pinches=args.pinches)
            if profile is not None:
                profile.disable()
            runs.append((result, time.process_time() - t0))
        med = {k: float(np.median([r.timings.get(k, 0.0) for r, _ in runs])) for k in STAGES}
        timed = sum(med[k] for k in TIMED)
        last = runs[-1][0]
        assert last.counts["candidates"] == 1000, last.counts
        scores = [g.score for g in last.grasps] or [0.0]
        row = f"{mode:>9} " + " ".join(f"{med[k] * 1000:>9.1f} ms" for k in STAGES)
        cpu = float(np.median([c for _, c in runs]))
        row += f" {timed * 1000:>7.1f} ms {1000 / timed:>8.0f} {cpu * 1000:>5.0f} ms"
        row += f" {last.counts['ik']:>5}"
        row += f" {last.counts['collision_free']:>5} {max(scores):>5.2f} {np.mean(scores):>5.2f}"
        print(row)
        if args.pinches:
            pinches = sum(g.descent > 0.0 for g in last.grasps)
            print(f"{'':>9} pinch candidates {last.counts['pinch_candidates']}, kept {pinches}")
    if profile is not None:
        print(f"\nmixed sampler, {args.repeats} plans under cProfile (times inflated by it):")
        pstats.Stats(profile).sort_stats(args.sort).print_stats(args.profile)


if __name__ == "__main__":
    main()
