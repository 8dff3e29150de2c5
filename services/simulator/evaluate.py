"""Try a plan's grasps on a scene with the lift tester: `python -m stair_grasp.simulator.evaluate`.

Takes a scene file (scenes.py JSON) and a grasp file in the form `plan` prints
(conventions.md: {"frame_id": "base", "grasps": [{"palm_pose": {...}, "spread", "preshape"}]};
version 2's grasps also carry their `descent`), runs one lift trial per grasp and prints one line
per grasp, or JSON with --json.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stair_grasp.simulator import lift, scenes
from stair_grasp.simulator.errors import SceneError, SimulatorError


def read_grasps(path: str | Path) -> list[tuple[np.ndarray, float, float, float]]:
    """(palm_pose (4, 4), spread, preshape, descent) of every grasp in a grasp JSON file, in
    `base`."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"{path}: cannot read grasps: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("frame_id", "base") != "base":
        raise SceneError(f"{path}: grasps must be a JSON object in frame 'base'")
    try:
        return [_grasp(g) for g in doc["grasps"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise SceneError(f"{path}: bad grasp: {type(exc).__name__}: {exc}") from exc


def _grasp(g: dict[str, Any]) -> tuple[np.ndarray, float, float, float]:
    """One grasp of the JSON: its palm matrix, spread, preshape and descent (version 2; 0 in
    version 1, whose palm is held still)."""
    pose = g["palm_pose"]
    q = np.asarray(pose["quaternion"], dtype=float)
    if q.shape != (4,) or abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise ValueError(f"quaternion {pose['quaternion']} is not a unit [x, y, z, w]")
    T = lift.pose_matrix(pose["position"], q)
    return T, float(g["spread"]), float(g["preshape"]), float(g.get("descent", 0.0))


def main(argv: Sequence[str] | None = None) -> int:
    """Print the lift tester's verdict on each grasp of a grasp file, on a scene file."""
    parser = argparse.ArgumentParser(prog="stair-grasp sim evaluate", description=main.__doc__)
    parser.add_argument("scene", type=Path, help="scene JSON (scenes.save_scene)")
    parser.add_argument("grasps", type=Path, help="grasp JSON (the `plan` output)")
    parser.add_argument("--workers", type=int, default=1, help="processes to spread trials over")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    try:
        scene = scenes.load_scene(args.scene)
        results = lift.lift_trials(scene, read_grasps(args.grasps), workers=args.workers)
    except SimulatorError as exc:
        print(f"error: {exc}")
        return 2
    if args.json:
        rows = [
            {
                "rank": i + 1,
                "success": r.success,
                "reason": r.reason,
                "object": r.object_name,
                "rise": r.rise,
            }
            for i, r in enumerate(results)
        ]
        print(json.dumps({"results": rows}, indent=1))
    else:
        for i, r in enumerate(results, 1):
            print(f"{i:3d} {r.reason:<22} {r.object_name or '-':<12} rise {r.rise:+.3f} m")
        ok = sum(r.success for r in results)
        print(f"{ok}/{len(results)} lifted")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
