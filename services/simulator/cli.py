"""`stair-grasp sim ...`: the simulator's commands.

Offline (no running services):
- `sim scene OUT.json [--kind clutter --seed 3]`: lay out and settle a scene, save it as JSON;
- `sim snapshot OUT.png [--scene clutter --seed 3]`: render the cell with the robot;
- `sim lift SCENE.json GRASPS.json`: try a plan's grasps with the floating-hand lift tester.
Against the running simulator (a bus request, for tests, evaluation and demos):
- `sim reset [--scene single|clutter] [--seed N]`: lay out a new scene, the arm home.
Only argparse at the top: MuJoCo loads when a command runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

KINDS = ("single", "clutter")


def register(subparsers: Any) -> None:
    """Add `sim` and its subcommands to the `stair-grasp` parser."""
    from stair_grasp.common import runtime

    sim = subparsers.add_parser("sim", help="simulator tools: scenes, snapshots, lift tests")
    sub = sim.add_subparsers(dest="sim_command", required=True)

    scene = sub.add_parser("scene", help="make a scene (settled by physics) and save it as JSON")
    scene.add_argument("out", type=Path)
    scene.add_argument("--kind", choices=KINDS, default="single")
    scene.add_argument("--seed", type=int, default=0)
    scene.add_argument("--objects", type=int, default=7, help="clutter: how many objects (>5)")
    scene.add_argument("--classes", default="", help="comma-separated object classes (default all)")
    scene.set_defaults(func=cmd_scene)

    snap = sub.add_parser("snapshot", help="render the scene and the robot to a PNG")
    snap.add_argument("args", nargs=argparse.REMAINDER, help="OUT.png [--scene ... --joints ...]")
    snap.set_defaults(func=cmd_snapshot)

    ev = sub.add_parser("lift", help="lift-test a grasp JSON (plan --json) on a scene JSON")
    ev.add_argument("args", nargs=argparse.REMAINDER, help="SCENE.json GRASPS.json [--json]")
    ev.set_defaults(func=cmd_lift)

    reset = sub.add_parser("reset", help="lay out a new scene in the running simulator")
    reset.add_argument("--scene", choices=(*KINDS, "file"), default="single")
    reset.add_argument("--seed", type=int, default=0)
    reset.add_argument("--scene-file", default="", help="with --scene file: a scene JSON")
    reset.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for it")
    runtime.add_client_args(reset)
    reset.set_defaults(func=cmd_reset)


def cmd_scene(args: argparse.Namespace) -> int:
    from stair_grasp.simulator import objects, scenes
    from stair_grasp.simulator.errors import SimulatorError

    classes = tuple(c for c in args.classes.split(",") if c) or objects.ALL_CLASSES
    try:
        if args.kind == "single":
            scene = scenes.single_object_scene(args.seed, classes)
        else:
            scene = scenes.clutter_scene(args.seed, args.objects, classes)
        scenes.save_scene(scene, args.out)
    except (SimulatorError, OSError) as exc:
        print(f"error: {exc}")
        return 2
    names = ", ".join(p.obj.name for p in scene.objects)
    print(f"wrote {args.out}: {len(scene.objects)} objects ({names})")
    return 0


def cmd_snapshot(args: argparse.Namespace) -> int:
    from stair_grasp.simulator import snapshot

    return snapshot.main(args.args)


def cmd_lift(args: argparse.Namespace) -> int:
    from stair_grasp.simulator import evaluate

    return evaluate.main(args.args)


def cmd_reset(args: argparse.Namespace) -> int:
    from stair_grasp.common import runtime
    from stair_grasp.common.bus import Bus, BusError
    from stair_grasp.schemas import SimReset, SimStatus, keys

    request = SimReset(kind=args.scene, seed=args.seed, scene_file=args.scene_file)
    try:
        with Bus("cli_sim", runtime.bus_config(args)) as bus:
            # a request sent before this new session has met the simulator finds no one to answer
            if bus.wait_for({"simulator"}, timeout=args.timeout):
                print(f"error: no simulator on the bus within {args.timeout:.1f} s")
                return 2
            status = bus.request(keys.SIM_RESET, request, SimStatus, timeout=args.timeout)
    except BusError as exc:
        print(f"error: {exc}")
        return 2
    if not status.ok:
        print(f"refused: {status.reason}")
        return 1
    print(f"new {args.scene} scene (seed {args.seed}): {', '.join(status.objects)}")
    return 0
