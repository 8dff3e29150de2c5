"""The simulator process: MuJoCo physics in real time, the virtual CAN bus, sensors, the Zenoh bus.

Threads: the socketcand server's thread serves the virtual pucks (the arm driver connects to it
with python-can, as to a real robot's socketcand) and, while the driver commands torques, steps
the World one control period per control cycle (lockstep, world.py); one thread steps the World
at the real-time factor whenever no driver clocks it; the pucks' timers run on simulated time;
another renders the ToF camera and the stereo pair and publishes them (sensor_feed.py); the bus
answers `sim/ground_truth` and `sim/reset` (tests and evaluation only) and publishes health at
1 Hz. Run: `python -m stair_grasp.simulator.service [--scene clutter --seed 3]`.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.common.barrett import SOCKETCAND_PORT
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.process import stop_event_on_signals
from stair_grasp.common.scheduling import parse as parse_scheduling
from stair_grasp.common.settings import env_values
from stair_grasp.schemas import keys
from stair_grasp.schemas.grasp import Pose
from stair_grasp.schemas.simulator import (
    GroundTruthRequest,
    ObjectPoses,
    ObjectState,
    SimReset,
    SimStatus,
)
from stair_grasp.simulator import scenes
from stair_grasp.simulator.errors import SimulatorError
from stair_grasp.simulator.objects import ALL_CLASSES
from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks
from stair_grasp.simulator.scenes import Scene
from stair_grasp.simulator.sensor_feed import SensorFeed
from stair_grasp.simulator.sensors import StereoSettings, ToFSettings
from stair_grasp.simulator.socketcand_server import SocketcandServer
from stair_grasp.simulator.textures import apply_textures
from stair_grasp.simulator.world import LOCKSTEP_MODES, World, WorldSettings

log = logging.getLogger(__name__)

SERVICE = "simulator"
#: The interpreter's thread switch interval, s (5 ms by default): short, so the CAN thread answers
#: a frame within a fraction of the driver's 2 ms period while the physics and sensor threads run.
SWITCH_INTERVAL = 0.0005
SCENE_KINDS = ("single", "clutter", "file", "empty")


@dataclass(frozen=True)
class SimSettings:
    """What the simulator process runs; read once at start-up (environment, then arguments)."""

    can_host: str = "127.0.0.1"
    can_port: int = SOCKETCAND_PORT
    scene: str = "single"  # single | clutter | file | empty
    seed: int = 0
    scene_file: str = ""
    classes: tuple[str, ...] = ()
    realtime_factor: float = 1.0
    lockstep: str = WorldSettings.lockstep  # how the driver's cycles clock the physics (world.py)
    control_period: float = WorldSettings.control_period  # s per control cycle ("period")
    tof_hz: float = ToFSettings.rate_hz  # 0 turns a camera off
    stereo_hz: float = StereoSettings.rate_hz
    #: The CAN thread's scheduling (common/scheduling.py), as the arm driver's control thread:
    #: a simulator starved of the CPU answers late and holds up every cycle of the driver.
    can_scheduling: str = "fifo:10"

    def __post_init__(self) -> None:
        try:
            parse_scheduling(self.can_scheduling)
        except ValueError as exc:
            raise SimulatorError(f"can_{exc}") from None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> SimSettings:
        """Read the STAIR_SIM_<FIELD> variables (e.g. STAIR_SIM_SEED, STAIR_SIM_TOF_HZ,
        STAIR_SIM_LOCKSTEP: elapsed, period or off) of `env` (default: the process's);
        SimulatorError names a variable whose value does not convert."""
        source = os.environ if env is None else env
        return cls(**env_values(cls, "STAIR_SIM_", source, SimulatorError))


def make_scene(
    kind: str, seed: int = 0, scene_file: str = "", classes: Sequence[str] = ()
) -> Scene:
    """The scene a settings or a SimReset names: "single", "clutter", "file" or "empty"."""
    chosen = tuple(classes) or ALL_CLASSES
    if kind == "single":
        return scenes.single_object_scene(seed, chosen)
    if kind == "clutter":
        return scenes.clutter_scene(seed, classes=chosen)
    if kind == "file":
        return scenes.load_scene(scene_file)
    if kind == "empty":
        return Scene(())
    raise SimulatorError(f"unknown scene kind {kind!r}: expected single, clutter, file or empty")


def ground_truth(world: World) -> ObjectPoses:
    """Every object's true pose and axis-aligned extents, now."""
    states = []
    with world.lock:
        poses = world.object_poses()
        for p in world.scene.objects:
            pos, quat = poses[p.obj.name]
            R = Rotation.from_quat(quat).as_matrix()
            b = p.obj.bounds(R)
            states.append(
                ObjectState(
                    name=p.obj.name,
                    object_class=p.obj.class_name,
                    pose=Pose(position=np.array(pos), quaternion=np.array(quat)),
                    size=b[1] - b[0],
                )
            )
        top = world.scene.table.top_z
    return ObjectPoses(stamp=time.time(), table_height=top, objects=states)


class SimulatorService:
    """The running simulator: world, physics thread, CAN server, bus handlers."""

    def __init__(self, settings: SimSettings, bus_config: BusConfig | None = None) -> None:
        self.settings = settings
        scene = make_scene(settings.scene, settings.seed, settings.scene_file, settings.classes)
        world_settings = WorldSettings(
            realtime_factor=settings.realtime_factor,
            lockstep=settings.lockstep,
            control_period=settings.control_period,
        )
        self.world = w = World(scene, world_settings, prepare=apply_textures)
        self.pucks = VirtualPucks(
            w,
            w,
            PuckSettings(),
            clock=w.clock,
            on_cycle=w.control_cycle,
            boot_clock=time.monotonic,
        )
        self.can = SocketcandServer(
            self.pucks, settings.can_host, settings.can_port, scheduling=settings.can_scheduling
        )
        self._stop = threading.Event()
        self._physics = threading.Thread(
            target=self.world.run_realtime, args=(self._stop,), name="physics", daemon=True
        )
        self._bus_config = bus_config
        self.bus: Bus | None = None
        self.sensors: SensorFeed | None = None

    def start(self) -> SimulatorService:
        self.can.start()
        self._physics.start()
        bus = self.bus = Bus(SERVICE, self._bus_config)
        bus.serve(keys.SIM_GROUND_TRUTH, GroundTruthRequest, lambda _req: ground_truth(self.world))
        bus.serve(keys.SIM_RESET, SimReset, self.reset)
        s = self.settings
        self.sensors = SensorFeed(self.world, bus, s.tof_hz, s.stereo_hz).start()
        bus.health.state = "ok"
        bus.publish_health()
        log.info(
            "simulator up: scene %s (%d objects), CAN on %s:%d",
            self.world.scene.kind,
            len(self.world.scene.objects),
            *self.can.address,
        )
        return self

    def reset(self, req: SimReset) -> SimStatus:
        """Lay out a new scene and put the robot home (braked, hand open, any e-stop released)."""
        try:
            scene = make_scene(req.kind, req.seed, req.scene_file, req.classes)
            self.pucks.idle_arm("the simulator was reset")
            self.world.reset(scene)
            self.pucks.reset_estop()
        except SimulatorError as exc:
            log.warning("reset refused: %s", exc)
            return SimStatus(ok=False, reason=str(exc))
        if self.bus is not None:
            self.bus.health.count("resets")
        return SimStatus(ok=True, objects=[p.obj.name for p in scene.objects])

    def stop(self) -> None:
        if self.sensors is not None:
            self.sensors.stop()
        self._stop.set()
        self._physics.join(timeout=2.0)
        self.can.stop()
        if self.bus is not None:
            self.bus.close()
            self.bus = None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulator until SIGINT or SIGTERM."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        env = SimSettings.from_env()
    except SimulatorError as exc:
        log.error("simulator cannot start: %s", exc)
        return 2
    parser = argparse.ArgumentParser(prog="stair-grasp-sim", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scene", default=env.scene, choices=("single", "clutter", "file", "empty")
    )
    parser.add_argument("--seed", type=int, default=env.seed)
    parser.add_argument("--scene-file", default=env.scene_file)
    parser.add_argument("--can-port", type=int, default=env.can_port)
    parser.add_argument("--realtime-factor", type=float, default=env.realtime_factor)
    parser.add_argument(
        "--lockstep",
        default=env.lockstep,
        choices=LOCKSTEP_MODES,
        help="how the driver's control cycles clock the physics (off: the physics thread alone)",
    )
    parser.add_argument("--control-period", type=float, default=env.control_period)
    parser.add_argument("--tof-hz", type=float, default=env.tof_hz)
    parser.add_argument("--stereo-hz", type=float, default=env.stereo_hz)
    args = parser.parse_args(argv)
    sys.setswitchinterval(SWITCH_INTERVAL)
    settings = replace(
        env,  # what has no argument (the CAN thread's scheduling, the classes) as the env says
        can_port=args.can_port,
        scene=args.scene,
        seed=args.seed,
        scene_file=args.scene_file,
        realtime_factor=args.realtime_factor,
        lockstep=args.lockstep,
        control_period=args.control_period,
        tof_hz=args.tof_hz,
        stereo_hz=args.stereo_hz,
    )
    try:
        service = SimulatorService(settings).start()
    except SimulatorError as exc:
        log.error("simulator cannot start: %s", exc)
        return 2
    stop_event_on_signals().wait()
    service.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
