"""Simulated scenes as the robot perceives them, and the worker pool that runs one job per scene.

A scene comes from the simulator's seeded generators; its time-of-flight and stereo frames are
rendered by the simulator's cameras and fused by perception into the cloud and table plane the
planner takes. Scenes run in spawned worker processes (MuJoCo rendering and physics per process).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import mujoco

from stair_grasp.grasp_planner.scene_input import SceneInput, from_scene
from stair_grasp.perception.inputs import SensorFrame
from stair_grasp.perception.pipeline import Pipeline as Perception
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.simulator import scenes, sensors, textures
from stair_grasp.simulator.errors import SceneError
from stair_grasp.simulator.scenes import Scene
from stair_grasp.simulator.world import World

log = logging.getLogger(__name__)


def make_scene(seed: int, clutter: bool, classes: Sequence[str]) -> Scene | None:
    """A settled simulator scene (single object or clutter of six) of the given classes; None
    (logged) for a seed whose objects cannot be laid, which costs that scene, not the run."""
    try:
        if clutter:
            return scenes.clutter_scene(seed, n_objects=6, classes=tuple(classes))
        return scenes.single_object_scene(seed, classes=tuple(classes))
    except SceneError as exc:
        log.warning("scene %d cannot be laid, left out: %s", seed, exc)
        return None


def perceive(scene: Scene, seed: int, captures: int = 1) -> list[SceneInput]:
    """Clouds perception makes of the simulator's ToF and stereo frames of `scene`, one per
    capture (each capture with its own sensor noise)."""
    world = World(scene, prepare=lambda spec, sc: textures.apply_textures(spec, sc, seed))
    mujoco.mj_forward(world.model, world.data)
    rig = sensors.default_rig(
        world.model, sensors.ToFSettings(seed=seed), sensors.StereoSettings(seed=seed + 1)
    )
    clouds = []
    try:
        tof_info, stereo_info = rig.infos()
        for _ in range(captures):
            frames = {
                "tof": SensorFrame("tof", tof_info, rig.tof.capture(world.data)),
                "stereo": SensorFrame("stereo", stereo_info, rig.stereo.capture(world.data)),
            }
            message, _ = Perception(PerceptionSettings(seed=seed)).run(frames, [])
            clouds.append(from_scene(message, source=f"simulated scene {scene.seed}"))
    finally:
        rig.close()
    return clouds


def run_scenes(
    jobs: Sequence[tuple[Any, ...]], worker: Callable[..., Any], workers: int
) -> list[Any]:
    """worker(job) for every job, over `workers` spawned processes (in order), logging progress."""
    t0, out = time.perf_counter(), []
    results: Iterator[Any]
    with contextlib.ExitStack() as stack:
        if workers <= 1 or len(jobs) < 2:
            results = map(worker, jobs)
        else:
            context = multiprocessing.get_context("spawn")
            pool = stack.enter_context(
                ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context)
            )
            results = pool.map(worker, jobs)
        for k, result in enumerate(results, 1):
            out.append(result)
            log.info("scene %d of %d done (%.0f s)", k, len(jobs), time.perf_counter() - t0)
    return out
