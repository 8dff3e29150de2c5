"""A picture of the simulated cell (table, objects, WAM and hand) rendered with mujoco.Renderer.

`python -m stair_grasp.simulator.snapshot OUT.png [--scene clutter --seed 3 --joints ready]`;
the `stair-grasp sim snapshot OUT.png` command calls `main`. Rendering is headless (EGL) unless
MUJOCO_GL says otherwise (see the package's __init__).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import cv2
import mujoco
import numpy as np

from stair_grasp.common.robot import params
from stair_grasp.simulator.errors import SimulatorError
from stair_grasp.simulator.world import World

POSES = {"home": params.WAM_HOME, "ready": params.WAM_READY}


def render(
    world: World,
    width: int = 960,
    height: int = 720,
    azimuth: float = 150.0,
    elevation: float = -25.0,
    distance: float = 1.9,
) -> np.ndarray:
    """An RGB image (height, width, 3) uint8 of the world now, seen from the front and above."""
    with world.lock:
        vis = world.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
        cam = mujoco.MjvCamera()
        cam.lookat[:] = (0.35, 0.0, -0.15)
        cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
        with mujoco.Renderer(world.model, height, width) as renderer:
            renderer.update_scene(world.data, cam)
            image: np.ndarray = renderer.render()
    return image


def save_png(image: np.ndarray, path: str | Path) -> None:
    """Write an RGB image as PNG."""
    if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise SimulatorError(f"cannot write {path}")


def main(argv: Sequence[str] | None = None) -> int:
    """Render a scene with the robot at a named pose or given joint angles to a PNG."""
    from stair_grasp.simulator.service import SCENE_KINDS, make_scene

    parser = argparse.ArgumentParser(prog="stair-grasp sim snapshot", description=main.__doc__)
    parser.add_argument("out", type=Path, help="PNG file to write")
    parser.add_argument("--scene", default="clutter", choices=SCENE_KINDS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scene-file", default="")
    parser.add_argument(
        "--joints",
        default="ready",
        help="home, ready, or 7 comma-separated joint angles in radians",
    )
    parser.add_argument("--size", default="960x720", help="WIDTHxHEIGHT")
    args = parser.parse_args(argv)
    try:
        q = _joints(args.joints)
        width, height = (int(v) for v in args.size.lower().split("x"))
        world = World(make_scene(args.scene, args.seed, args.scene_file))
        world.reset_state(q)
        save_png(render(world, width, height), args.out)
    except (SimulatorError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    print(f"wrote {args.out} ({len(world.scene.objects)} objects)")
    return 0


def _joints(text: str) -> np.ndarray:
    if text in POSES:
        return np.asarray(POSES[text], dtype=float)
    q = np.array([float(v) for v in text.split(",")])
    if q.shape != (params.N_JOINTS,):
        raise ValueError(f"--joints needs {params.N_JOINTS} angles, got {q.size}")
    return q


if __name__ == "__main__":
    raise SystemExit(main())
