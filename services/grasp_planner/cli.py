"""`stair-grasp plan`: ranked grasps for a scene file, offline (no bus, no running services).

Only light modules at the top: the planner (NumPy, coal, Pinocchio, scikit-learn) loads when
a command runs. (`train` and `eval` drive the simulator: they are the laboratory's, `lab/cli.py`.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

#: Exit codes of `plan`: grasps printed; no grasp (the reason on stderr); unusable input.
EXIT_OK, EXIT_NO_GRASP, EXIT_BAD_INPUT = 0, 1, 2


def register(subparsers: Any) -> None:
    """Add `plan`."""
    plan = subparsers.add_parser(
        "plan",
        help="rank grasps on a scene file (.npz bundle, .pcd or .ply, metres in `base`)",
        description=(
            "Rank grasps on a scene file: the paper's pipeline (grasp points, orientations, arm "
            "IK, finger configuration and collision, features, classifier). What the file "
            "does not carry the planner makes from the points: the table plane, where the "
            "cameras stood, their depth views (for what they could not see), and grasp points "
            "sampled from the cloud where no images come. --pinches also offers pinch grasps "
            "of thin objects lying flat, whose palm moves on along its approach while the "
            "fingers close (grasp JSON version 2: each grasp's `descent`). Exit status 0 with "
            "grasps, 1 when none was found (the reason on stderr), 2 on unusable input."
        ),
    )
    plan.add_argument("scene", type=Path, help="BUNDLE.npz, CLOUD.pcd or CLOUD.ply")
    plan.add_argument("--json", action="store_true", help="print the grasp JSON of conventions.md")
    plan.add_argument(
        "--hand-only", action="store_true", help="no arm IK or arm collision (joints null)"
    )
    plan.add_argument("--top", type=int, default=10, metavar="K", help="grasps to print (10)")
    plan.add_argument("--pinches", action="store_true",
                      help="pinch grasps too, for a robot that executes them (grasp JSON "
                      "version 2)")  # fmt: skip
    plan.add_argument(
        "--orientations",
        choices=("uniform", "informed", "mixed"),
        default=None,
        help="orientation sampler (default: the settings', mixed)",
    )
    plan.add_argument("--settings", type=Path, default=None, help="planner settings TOML file")
    plan.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    plan.set_defaults(func=cmd_plan)


def cmd_plan(args: argparse.Namespace) -> int:
    import json
    import logging
    from dataclasses import replace

    from stair_grasp.grasp_planner.errors import PlannerError
    from stair_grasp.grasp_planner.pipeline import Planner
    from stair_grasp.grasp_planner.scene_input import load_scene_file
    from stair_grasp.grasp_planner.settings import PlannerSettings

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.top < 1:
        print("stair-grasp plan: --top must be >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        settings = PlannerSettings.load()
        if args.settings is not None:
            settings = settings.with_toml(args.settings)
        if args.seed is not None:
            settings = replace(settings, seed=args.seed)
        if args.orientations is not None:
            settings = replace(
                settings, orientations=replace(settings.orientations, mode=args.orientations)
            )
        scene = load_scene_file(args.scene)
        result = Planner(settings).plan(
            scene,
            request_id=str(args.scene),
            hand_only=args.hand_only,
            top_k=args.top,
            pinches=args.pinches,
        )
    except PlannerError as exc:
        print(f"stair-grasp plan: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(format_table(result))
    if not result.grasps:
        print(f"stair-grasp plan: no grasp: {result.reason}", file=sys.stderr)
        return EXIT_NO_GRASP
    return EXIT_OK


def format_table(result: Any) -> str:
    """A GraspList as a table a person reads: one row per grasp, then the stages."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    lines = [
        f"{'rank':>4} {'score':>6}  {'position (m)':^22}  {'approach':^20} "
        f"{'spread':>6} {'preshape':>8} {'descent':>7}  joints (rad)"
    ]
    for g in result.grasps:
        z = Rotation.from_quat(g.palm_pose.quaternion).as_matrix()[:, 2]
        pos = " ".join(f"{v:+.3f}" for v in g.palm_pose.position)
        app = " ".join(f"{v:+.2f}" for v in z)
        joints = "-" if g.joints is None else " ".join(f"{v:+.2f}" for v in np.asarray(g.joints))
        lines.append(
            f"{g.rank:>4} {g.score:>6.3f}  {pos:>22}  {app:>20} "
            f"{g.spread:>6.2f} {g.preshape:>8.2f} {g.descent:>7.3f}  {joints}"
        )
    if not result.grasps:
        lines.append(f"(no grasp: {result.reason})")
    stages = "  ".join(f"{k} {v * 1000:.0f} ms" for k, v in result.timings.items())
    kept = "  ".join(f"{k} {v}" for k, v in result.counts.items())
    lines += ["", f"stages: {stages}", f"counts: {kept}"]
    return "\n".join(lines)
