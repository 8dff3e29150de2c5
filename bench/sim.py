"""Simulator benchmarks: physics (world stepping, scenes, lift tester), CAN and sensors.

Run: `python bench/sim.py [--quick]`. Prints one table row per measurement. Each row is a
function returning Row(name, value, unit, note); add rows to the section they belong to.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stair_grasp.common import barrett as bt
from stair_grasp.common.robot import params
from stair_grasp.simulator import lift, objects, physics, scenes, shapes
from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks
from stair_grasp.simulator.scenes import PlacedObject, Scene
from stair_grasp.simulator.sensors import default_rig
from stair_grasp.simulator.textures import apply_textures
from stair_grasp.simulator.world import World


@dataclass(frozen=True)
class Row:
    name: str
    value: float
    unit: str
    note: str = ""


def _timed(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of fn over `repeat` calls, seconds."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# --- physics --------------------------------------------------------------------------------------


def world_build(quick: bool) -> Row:
    scene = scenes.clutter_scene(1)
    t = _timed(lambda: World(scene), 3 if quick else 10)
    return Row("world build (WAM + hand + 6-8 objects)", t * 1e3, "ms")


def world_step(quick: bool) -> Row:
    world = World(scenes.clutter_scene(1))
    world.reset_state(params.WAM_READY)
    world.set_idle(braked=True)
    n = 1000 if quick else 5000
    t = _timed(lambda: world.step(n), 1)
    rtf = n * physics.TIMESTEP / t
    return Row("world step (2 ms, hand drive each step)", n / t, "steps/s", f"{rtf:.1f}x real time")


def single_scene(quick: bool) -> Row:
    seeds = iter(range(10_000))
    t = _timed(lambda: scenes.single_object_scene(next(seeds)), 5 if quick else 20)
    return Row("single-object scene, laid + settled", t * 1e3, "ms")


def clutter(quick: bool) -> Row:
    seeds = iter(range(10_000))
    t = _timed(lambda: scenes.clutter_scene(next(seeds)), 3 if quick else 10)
    return Row("clutter scene (7 objects), laid + settled", t * 1e3, "ms")


def _block_scene() -> tuple[Scene, np.ndarray]:
    half = (0.03, 0.03, 0.05)
    blk = objects.ObjectSpec("block", "block", (shapes.box(half),), 0.2, 0.6, (0.7, 0.5, 0.3, 1))
    z = physics.TABLE_TOP_Z + half[2] + 0.001
    scene = scenes.settle_scene(Scene((PlacedObject(blk, (0.55, 0.0, z), (0, 0, 0, 1)),)))
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, 1.0, -1.0])
    T[:3, 3] = (0.55, 0.0, scene.objects[0].position[2] + half[2] + 0.03)
    return scene, T


def lift_full(quick: bool) -> Row:
    scene, T = _block_scene()
    tester = lift.LiftTester(scene)
    n = 10 if quick else 40
    t0, c0 = time.perf_counter(), time.process_time()
    results = [tester.trial(T, 0.0, 0.6) for _ in range(n)]
    rate, cpu_rate = n / (time.perf_counter() - t0), n / (time.process_time() - c0)
    ok = sum(r.success for r in results)
    same = len({(r.rise, r.finger_positions) for r in results}) == 1
    note = (
        f"{cpu_rate:.1f} per CPU-second; {ok}/{n} lifted, "
        f"{results[0].sim_time:.1f} s simulated each, identical: {same}"
    )
    return Row("lift trial, full (approach, close, lift, hold)", rate, "trials/s", note)


def lift_random(quick: bool) -> Row:
    """Random top-down grasps over random objects: the mix a planner's training run sees."""
    rng = np.random.default_rng(0)
    n_scenes, per_scene = (4, 10) if quick else (16, 25)
    reasons: Counter[str] = Counter()
    trials, wall = 0, 0.0
    for seed in range(n_scenes):
        scene = scenes.single_object_scene(seed)
        t0 = time.perf_counter()
        tester = lift.LiftTester(scene)
        (p,) = scene.objects
        top = p.position[2] + p.obj.bounds()[1, 2]
        for _ in range(per_scene):
            yaw = rng.uniform(-np.pi, np.pi)
            T = np.eye(4)
            c, s = np.cos(yaw), np.sin(yaw)
            T[:3, :3] = np.array([[-c, -s, 0.0], [-s, c, 0.0], [0.0, 0.0, -1.0]])
            T[:3, 3] = (p.position[0], p.position[1], top + rng.uniform(0.0, 0.06))
            T[:2, 3] += rng.normal(0.0, 0.01, 2)
            r = tester.trial(T, rng.uniform(0, np.pi / 2), rng.uniform(0.0, 1.2))
            reasons[r.reason] += 1
            trials += 1
        wall += time.perf_counter() - t0
    note = ", ".join(f"{k} {v}" for k, v in reasons.most_common())
    return Row("lift trial, random grasps (incl. compile)", trials / wall, "trials/s", note)


PHYSICS: list[Callable[[bool], Row]] = [
    world_build,
    world_step,
    single_scene,
    clutter,
    lift_full,
    lift_random,
]

# --- CAN (virtual pucks, socketcand server): add row functions here -------------------------------


def lockstep_cycle(quick: bool) -> Row:
    """One driver cycle as the pucks see it (group GET P, both packed-torque frames) with its
    lockstep physics step: the CAN thread's work per 2 ms control period, no sockets."""
    world = World(scenes.clutter_scene(1))
    world.reset_state(params.WAM_READY)
    wam = VirtualPucks(
        world,
        world,
        PuckSettings(start_awake=True),
        clock=world.clock,
        on_cycle=world.control_cycle,
    )
    get_p = bt.get_frame(bt.GROUP_WAM, 48)
    torques = bt.wam_torque_frames([0] * params.N_JOINTS)
    n = 500 if quick else 2500

    def cycles() -> None:
        for _ in range(n):
            wam.handle(get_p)
            for frame in torques:
                wam.handle(frame)

    t = _timed(cycles, 1)
    period = world.settings.control_period
    note = f"{t / n / period:.0%} of a {period * 1e3:.0f} ms period; {world.cycles} stepped"
    return Row("lockstep cycle: GET P + 2 torque frames + step", t / n * 1e6, "us", note)


CAN: list[Callable[[bool], Row]] = [lockstep_cycle]

# --- sensors (ToF, stereo rendering) ------------------------------------------------------------


def _camera_rate(which: str, quick: bool) -> Row:
    """Frames per second one camera of the default rig renders, alone on one core."""
    world = World(scenes.clutter_scene(1), prepare=apply_textures)
    rig = default_rig(world.model)
    camera = rig.tof if which == "tof" else rig.stereo
    camera.capture(world.data)  # the first frame sets the renderer up
    n = 10 if quick else 40
    t = _timed(lambda: camera.capture(world.data), n)
    rig.close()
    size = "176x144 depth + amplitude" if which == "tof" else "2 x 640x480 RGB"
    return Row(f"{which} capture ({size})", 1.0 / t, "frames/s", f"{t * 1e3:.1f} ms a frame")


def tof_rate(quick: bool) -> Row:
    return _camera_rate("tof", quick)


def stereo_rate(quick: bool) -> Row:
    return _camera_rate("stereo", quick)


SENSORS: list[Callable[[bool], Row]] = [tof_rate, stereo_rate]

SECTIONS = {"physics": PHYSICS, "can": CAN, "sensors": SENSORS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--section", choices=sorted(SECTIONS), action="append")
    args = parser.parse_args()
    print(f"{'section':<9} {'measurement':<48} {'value':>10} {'unit':<9} note")
    for section in args.section or list(SECTIONS):
        for bench in SECTIONS[section]:
            row = bench(args.quick)
            print(f"{section:<9} {row.name:<48} {row.value:>10.1f} {row.unit:<9} {row.note}")


if __name__ == "__main__":
    main()
