"""Benchmark: OMPL PRM and RRTConnect queries for grasps in a tabletop scene with a cloud.

The scene: a table (its top sampled every 5 mm, as a fused cloud would hold it) and a few boxes
and cylinders on it (surface points). Grasps: top grasps over each object at several yaws and
side grasps from the front. Every grasp is planned in full (`MotionPlanner.plan_grasp`) from the
ready pose, once per planner, the PRM keeping its roadmap across the queries of the scene.
`--candidates pipeline` plans the grasp planner's own candidates instead (scored alike).
Printed: the OMPL query times (median / p90), the whole per-grasp planning time (wall clock, and
CPU time: the machine may be shared), how many grasps got a plan, the checks per transit, the
state validity checker's cost, and how long the arm takes over each planned segment.
Run: python bench/motion.py [--rounds 3] [--objects 6] [--timeout 1.0]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter, defaultdict

import numpy as np
from ompl import util as ou
from scipy.spatial.transform import Rotation

from stair_grasp.common.robot import params
from stair_grasp.grasp_planner.arm_collision import ArmCollisionChecker, points_above_table
from stair_grasp.grasp_planner.motion import GraspRejectedError, MotionPlanner, MotionSettings
from stair_grasp.schemas import Grasp, Pose

TABLE_Z = -0.10
TABLE = np.array([0.0, 0.0, 1.0, -TABLE_Z])


def surface(rng: np.random.Generator, kind: str, size: np.ndarray, n: int) -> np.ndarray:
    """Points on a box (size = extents) or an upright cylinder (size = (d, d, h)), centred at 0."""
    if kind == "box":
        pts = rng.uniform(-0.5, 0.5, (n, 3)) * size
        face = rng.integers(0, 3, n)
        pts[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * size[face] / 2
        return np.asarray(pts)
    angle = rng.uniform(0, 2 * np.pi, n)
    r = np.where(rng.uniform(size=n) < 0.7, 1.0, np.sqrt(rng.uniform(size=n))) * size[0] / 2
    z = np.where(r < size[0] / 2, size[2] / 2, rng.uniform(-0.5, 0.5, n) * size[2])
    return np.asarray(np.c_[r * np.cos(angle), r * np.sin(angle), z])


def tabletop(rng: np.random.Generator, n_objects: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The cloud (N, 3) and each object's (centre, size)."""
    xs, ys = np.arange(0.25, 1.05, 0.005), np.arange(-0.6, 0.6, 0.005)
    gx, gy = np.meshgrid(xs, ys)
    clouds = [np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, TABLE_Z)]]
    objects: list[np.ndarray] = []
    while len(objects) < n_objects:
        size = rng.uniform([0.04, 0.04, 0.06], [0.12, 0.12, 0.22])
        centre = np.array([rng.uniform(0.4, 0.72), rng.uniform(-0.4, 0.4), TABLE_Z + size[2] / 2])
        if any(np.linalg.norm(centre[:2] - o[0][:2]) < 0.16 for o in objects):
            continue
        kind = "box" if len(objects) % 2 == 0 else "cylinder"
        clouds.append(centre + surface(rng, kind, size, 3000))
        objects.append(np.stack([centre, size]))
    return np.concatenate(clouds), objects


def grasps(objects: list[np.ndarray]) -> list[Grasp]:
    out = []
    for centre, size in objects:
        top = centre[2] + size[2] / 2
        for yaw in (0.0, np.pi / 4, np.pi / 2, 3 * np.pi / 4):
            rot = Rotation.from_euler("xz", [np.pi, yaw])  # palm +z down
            out.append(((centre[0], centre[1], top + 0.06), rot))
        side = Rotation.from_euler("yz", [np.pi / 2, 0.0])  # palm +z along base +x
        out.append(((centre[0] - size[0] / 2 - 0.06, centre[1], centre[2]), side))
    return [
        Grasp(
            rank=i + 1,
            score=0.5,
            palm_pose=Pose(position=np.array(p, float), quaternion=r.as_quat()),
            spread=0.0,
            preshape=0.6,
        )
        for i, (p, r) in enumerate(out)
    ]


class _Unranked:
    """Scores every candidate alike: the order does not matter to the motion planner's timing."""

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        return np.full(len(features), 0.5)


def pipeline_grasps(cloud: np.ndarray, top_k: int = 40) -> list[Grasp]:
    """The grasp planner's candidates on the cloud (IK, hand and arm checks), unranked."""
    from stair_grasp.grasp_planner.pipeline import Planner
    from stair_grasp.grasp_planner.scene_input import SceneInput

    view = np.array([[-0.15, 0.0, 0.62]])
    scene = SceneInput(points=cloud, viewpoints=view, table_plane=TABLE)
    return Planner(scorer=_Unranked()).plan(scene, "bench", top_k=top_k).grasps


def stats(values: list[float]) -> str:
    if not values:
        return f"{'-':>9} {'-':>9}"
    v = np.array(values) * 1e3
    return f"{np.median(v):>9.1f} {np.percentile(v, 90):>9.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=3, help="passes over the grasps")
    parser.add_argument("--objects", type=int, default=6)
    parser.add_argument("--timeout", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--prm-neighbors", type=int, default=MotionSettings().prm_neighbors)
    parser.add_argument("--planners", nargs="+", default=["prm", "rrtconnect"])
    parser.add_argument(
        "--candidates",
        choices=["synthetic", "pipeline"],
        default="synthetic",
        help="synthetic top and side grasps, or the grasp planner's own candidates",
    )
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    ou.RNG.setSeed(args.seed + 1)
    cloud, objects = tabletop(rng, args.objects)
    candidates = grasps(objects) if args.candidates == "synthetic" else pipeline_grasps(cloud)
    print(
        f"scene: {len(cloud)} points, {len(objects)} objects, "
        f"{len(candidates)} {args.candidates} grasps"
    )

    checker = ArmCollisionChecker(points_above_table(cloud, TABLE, 0.01), TABLE, 0.0, 0.6)
    qs = rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (5000, 7))
    t0, c0 = time.perf_counter(), time.process_time()
    free = sum(checker.collision_free(q) for q in qs)
    per_check = (time.perf_counter() - t0) / len(qs)
    per_cpu = (time.process_time() - c0) / len(qs)
    print(
        f"checker: {per_check * 1e6:.1f} us per check, {1 / per_check:.0f} checks/s; "
        f"{per_cpu * 1e6:.1f} us of CPU per check "
        f"(random configurations, {100 * free / len(qs):.0f} % free)"
    )

    print(
        f"\n{'planner':>10} {'queries':>7} {'solved %':>8} {'query med ms':>12} "
        f"{'p90':>9} {'grasp med ms':>12} {'p90':>9} {'planned':>8} {'checks/query':>12}"
    )
    for planner in args.planners:
        motion = MotionPlanner(MotionSettings(prm_neighbors=args.prm_neighbors))
        motion.set_scene(cloud, TABLE, key="bench")
        totals, cpu, planned, reasons, checks = [], [], 0, Counter[str](), []
        durations: defaultdict[str, list[float]] = defaultdict(list)
        first_pass = 0
        for _ in range(args.rounds):
            for g in candidates:
                before, n0 = len(motion.queries), motion.transit_checks
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    segments = motion.plan_grasp(params.WAM_READY, g, planner, args.timeout)
                    planned += 1
                    for seg in segments:
                        durations[seg.name].append(float(seg.times[-1]))
                except GraspRejectedError as exc:
                    reasons[str(exc).split(":")[0].split(" (")[0]] += 1
                if len(motion.queries) > before:
                    totals.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                    checks.append(motion.transit_checks - n0)
            first_pass = first_pass or len(motion.queries)
        queries = list(motion.queries)
        solved = [q.seconds for q in queries if q.solved]
        print(
            f"{planner:>10} {len(queries):>7} {100 * len(solved) / max(len(queries), 1):>8.0f} "
            f"{stats([q.seconds for q in queries]):>22} {stats(totals):>22} "
            f"{planned:>8} {np.median(checks) if checks else 0:>12.0f}"
        )
        print(f"{'':>10} CPU per planned grasp (all threads): {stats(cpu)} (median, p90 ms)")
        if args.rounds > 1:
            print(
                f"{'':>10} first pass {stats([q.seconds for q in queries[:first_pass]])}, "
                f"later passes {stats([q.seconds for q in queries[first_pass:]])} (median, p90 ms)"
            )
        if planner == "prm" and queries:
            size = max(q.milestones for q in queries)
            print(f"{'':>10} largest roadmap (one per hand shape): {size} milestones")
        print(
            f"{'':>10} arm motion per segment, median / p90 s: "
            + ", ".join(
                f"{name} {np.median(d):.2f} / {np.percentile(d, 90):.2f}"
                for name, d in durations.items()
                if name in ("pre_grasp", "approach", "lift")
            )
        )
        for reason, n in reasons.most_common():
            print(f"{'':>10} rejected {n}x: {reason}")


if __name__ == "__main__":
    main()
