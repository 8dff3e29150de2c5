"""`stair-grasp capture OUT.npz`: the current scene as a bundle (conventions.md).

From the running instance (the next perception/scene message), or with `--replay DIR` offline
from a recorded directory of frames. Only argparse at the top: the rest loads when it runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

#: Exit codes: written; no scene came; unusable input.
EXIT_OK, EXIT_NO_SCENE, EXIT_BAD_INPUT = 0, 1, 2


def register(subparsers: Any) -> None:
    """Add `capture`."""
    from stair_grasp.common import runtime

    cap = subparsers.add_parser(
        "capture",
        help="write the current scene as a .npz bundle (points, viewpoints, camera views)",
        description=(
            "Write the scene perception publishes next as a bundle in the format of "
            "conventions.md, for `stair-grasp plan`. With --replay, perceive a recorded "
            "directory of frames offline instead (no running instance needed)."
        ),
    )
    cap.add_argument("out", type=Path, help="OUT.npz")
    cap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for a scene")
    cap.add_argument("--replay", type=Path, default=None, help="a recorded directory of frames")
    runtime.add_client_args(cap)
    cap.set_defaults(func=cmd_capture)


def cmd_capture(args: argparse.Namespace) -> int:
    from stair_grasp.common import runtime
    from stair_grasp.common.scene_files import SceneFileError, write_bundle
    from stair_grasp.perception.capture import (
        CaptureError,
        capture_scene,
        perceive_recording,
        scene_to_bundle,
    )
    from stair_grasp.perception.errors import PerceptionError
    from stair_grasp.perception.settings import PerceptionSettings

    if args.out.suffix != ".npz":
        print(f"capture: {args.out}: the bundle must be a .npz file", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if args.replay is not None:
            scene = perceive_recording(args.replay, PerceptionSettings.load())
        else:
            scene = capture_scene(runtime.bus_config(args), args.timeout)
        path = write_bundle(args.out, scene_to_bundle(scene))
    except CaptureError as exc:
        print(f"capture: {exc}", file=sys.stderr)
        return EXIT_NO_SCENE
    except (PerceptionError, SceneFileError) as exc:
        print(f"capture: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    cams = ", ".join(c.name for c in scene.cameras) or "none"
    missing = f"; missing: {', '.join(scene.sensors_missing)}" if scene.sensors_missing else ""
    print(f"wrote {path}: {len(scene.points)} points, cameras: {cams}{missing}")
    return EXIT_OK
