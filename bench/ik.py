"""Benchmark: closed-form WAM IK solves per second, and the Pinocchio FK residual of its solutions.

Targets are palm poses of random joint configurations within limits (all reachable).
Run: python bench/ik.py [--targets 1000 4000] [--samples 8 15 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import kinematics


def targets(n: int, rng: np.random.Generator) -> np.ndarray:
    arm = model.arm_model()
    data = arm.createData()
    qs = rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (n, 7))
    return np.array([model.fk_palm(arm, q, data).homogeneous for q in qs])


def max_residual(poses: np.ndarray, q: np.ndarray, valid: np.ndarray, limit: int = 2000) -> float:
    arm = model.arm_model()
    data = arm.createData()
    idx = np.argwhere(valid)[:limit]
    errs = [np.abs(model.fk_palm(arm, q[i, s], data).homogeneous - poses[i]).max() for i, s in idx]
    return max(errs, default=float("nan"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--targets", type=int, nargs="+", default=[100, 1000, 4000])
    parser.add_argument("--samples", type=int, nargs="+", default=[1, 8, 15, 30])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(
        f"{'targets':>8} {'J3 samples':>10} {'best ms':>9} {'targets/s':>11} "
        f"{'candidates/s':>13} {'valid/target':>12} {'solved %':>8} {'max FK err':>10}"
    )
    for n in args.targets:
        poses = targets(n, rng)
        for m in args.samples:
            redundancy = np.linspace(params.WAM_LOWER[2], params.WAM_UPPER[2], m)
            best = np.inf
            for _ in range(args.repeats):
                start = time.perf_counter()
                q, valid = kinematics.ik_palm(poses, redundancy)
                best = min(best, time.perf_counter() - start)
            print(
                f"{n:>8} {m:>10} {best * 1e3:>9.1f} {n / best:>11.0f} "
                f"{n * m * kinematics.BRANCHES / best:>13.0f} {valid.sum(1).mean():>12.1f} "
                f"{100 * valid.any(1).mean():>8.1f} {max_residual(poses, q, valid):>10.1e}"
            )


if __name__ == "__main__":
    main()
