"""The simulated robot cell: WAM and BarrettHand, the table and a scene's objects in MuJoCo.

The robot comes from the shared URDF (`stair_grasp.common.robot.urdf.wam_urdf`) through
`mujoco.MjSpec.from_string`; its root `base` is MuJoCo's world origin, so every pose here is in
`base` (DH frame 0 at the shoulder; the mount plate is WAM_BASE_HEIGHT below). Added here:
- seven torque motors on the arm joints, limited only by what the pucks can produce at their
  saturation (`PUCK_JOINT_TORQUE_LIMITS`; the virtual pucks saturate the torques they are sent,
  the controller's WAM_TORQUE_LIMITS are the driver's, and the URDF's effort, which MuJoCo reads
  as the joints' actuator force range, is replaced by the same); gravity compensation is the
  driver's job, as on the real arm;
- the hand's actuators and TorqueSwitch drive (hand.py);
- idle brakes: while idle, the arm joints get BRAKE_DAMPING (the shorted windings of real pucks);
- a site 350 mm past the elbow on the forearm, whose speed the safety module watches;
- the table and the scene's objects (physics.py), with the shared contact settings, and a
  ceiling light.
Robot geoms collide with the table and objects but not with each other.

World implements the pucks' JointIO and HandIO protocols (pucks.py, pucks_hand.py). Every public
method takes the world's lock (a burst of steps takes it per step), so the CAN server thread, the
physics thread and the sensors can share it.

Clocking ("lockstep"): while a host commands torques, `control_cycle()` (called by the pucks when a
cycle's packed torques are in) advances the physics, so simulated time follows the controller
whatever the load on the simulator, and `run_realtime` only waits. How far one cycle advances:
- "period" (default): exactly one `control_period`, one physics step: simulated time = cycles x
  period, the same small work in the CAN thread every cycle. A late cycle slows the world down
  (a driver sampling its trajectory on its wall clock then lags it; bench/arm.py shows how much);
- "elapsed": the host's time since its previous cycle (times the real-time factor), in whole
  steps, the remainder carried over, at most MAX_BURST steps: real time against the CAN clock.
  Under load its bursts after late cycles delay the next replies (more missed deadlines);
- "off": cycles are ignored, the physics thread alone keeps real time.
After `lockstep_idle` of wall time with no cycle while the arm is idle or braked, `run_realtime`
steps in real time again, from where the physics is (no catching up), so objects settle and
fingers move. While the host commands torques, a stalled host (a loaded machine) stops the world
instead, for up to `lockstep_torque_idle` of wall time: stepping on under its last torques would
move the arm uncontrolled; beyond that the host is taken to be gone and real time resumes (the
pucks' heartbeat, on simulated time, then idles the arm). `clock()` is the simulated time,
continuous across resets: the pucks' clock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from stair_grasp.common.robot import params
from stair_grasp.common.robot.urdf import ARM_JOINTS, wam_urdf
from stair_grasp.simulator import hand, physics
from stair_grasp.simulator.errors import CommandError, ModelError
from stair_grasp.simulator.scenes import Scene
from stair_grasp.simulator.shapes import Quat, Vec3

log = logging.getLogger(__name__)

SAFETY_SITE = "safety_point"
#: Most physics steps run_realtime takes at once when catching up (10 ms).
MAX_BURST = 5
#: Behind real time by more than this, run_realtime gives up catching up and skips ahead, s.
MAX_LAG = 0.1
LOCKSTEP_MODES = ("period", "elapsed", "off")
#: The point the safety module watches, on the forearm (link 5), past the elbow.
SAFETY_POINT_DISTANCE = 0.35
#: The largest joint torques (7,), N m, the WAM's pucks can produce: joint torque =
#: J2MPᵀ · (puck torque / IPNM) with each puck torque within ±PUCK_TORQUE_MAX (barrett-wam.md 4).
PUCK_JOINT_TORQUE_LIMITS = np.abs(params.WAM_J2MP.T) @ (params.PUCK_TORQUE_MAX / params.WAM_IPNM)


class StopFlag(Protocol):
    """What run_realtime watches: a threading or a multiprocessing Event."""

    def is_set(self) -> bool: ...


@dataclass(frozen=True)
class WorldSettings:
    """Simulation parameters of the arm that are not robot numbers (those are in params)."""

    joint_damping: float = 0.1  # N m s/rad, viscous friction of each arm joint
    joint_armature: float = 0.01  # kg m^2, reflected rotor inertia added to each arm joint
    brake_damping: float = 200.0  # N m s/rad while the pucks are idle
    realtime_factor: float = 1.0  # simulated seconds per wall-clock second in run_realtime
    lockstep: str = "period"  # how host control cycles clock the physics: period | elapsed | off
    control_period: float = 0.002  # s per host control cycle ("period"; a multiple of TIMESTEP)
    lockstep_idle: float = 0.05  # s of wall time without a cycle before real-time stepping resumes
    lockstep_torque_idle: float = 1.0  # the same while the arm is under torque control


class World:
    """The MuJoCo model and state of the robot cell, with the physics interface the pucks use."""

    def __init__(
        self,
        scene: Scene | None = None,
        settings: WorldSettings | None = None,
        prepare: Callable[[mujoco.MjSpec, Scene], object] | None = None,
    ) -> None:
        """`prepare(spec, scene)` runs on every build just before compiling (e.g. textures)."""
        self.settings = settings or WorldSettings()
        self.lock = threading.RLock()
        self._prepare = prepare
        self._clock_offset = 0.0  # simulated time before the last reset, s
        self._last_cycle = -np.inf  # time.monotonic() of the last control cycle
        self._torqued = False  # torques commanded since the arm was last idled
        self.cycles = 0  # control cycles stepped in lockstep
        self._owed = 0.0  # s of host time not yet stepped ("elapsed": less than one step)
        self.skipped = 0.0  # s of real time run_realtime could not simulate (skipped ahead)
        self._build(scene or Scene(()))
        if self.settings.lockstep not in LOCKSTEP_MODES:
            raise ModelError(
                f"lockstep must be one of {LOCKSTEP_MODES}: {self.settings.lockstep!r}"
            )
        steps = self.settings.control_period / self.model.opt.timestep
        self._cycle_steps = round(steps)
        if self._cycle_steps < 1 or abs(steps - self._cycle_steps) > 1e-6:
            raise ModelError(
                f"control period {self.settings.control_period} s is not a multiple of the "
                f"{self.model.opt.timestep} s physics step"
            )

    def _build(self, scene: Scene) -> None:
        s = self.settings
        spec = mujoco.MjSpec.from_string(wam_urdf())
        physics.keep_urdf_inertia(spec)
        physics.apply_options(spec)
        spec.compiler.discardvisual = False  # the URDF's visuals are gone; keep added materials
        spec.modelname = "stair_cell"
        for name in ARM_JOINTS:
            j = spec.joint(name)
            j.damping = [s.joint_damping, 0.0, 0.0]
            j.armature = s.joint_armature
        for name, limit in zip(ARM_JOINTS, PUCK_JOINT_TORQUE_LIMITS, strict=True):
            spec.joint(name).actfrcrange = [-float(limit), float(limit)]
            a = spec.add_actuator(
                name=f"{name}_motor", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
            )
            a.set_to_motor()
            a.ctrllimited = True
            a.ctrlrange = [-float(limit), float(limit)]
        hand.add_hand_actuators(spec)
        for g in spec.geoms:  # robot geoms: touch the world, not each other
            g.contype, g.conaffinity = 2, 1
        spec.body("wam_link5").add_site(name=SAFETY_SITE, pos=[0.0, 0.0, SAFETY_POINT_DISTANCE])
        physics.add_table(spec, scene.table)
        spec.worldbody.add_light(
            name="ceiling",
            pos=[0.5, 0.0, 1.5],
            dir=[0.0, 0.0, -1.0],
            diffuse=[0.7, 0.7, 0.7],
            castshadow=False,
        )
        for p in scene.objects:
            physics.add_object(spec, p.obj, p.position, p.quaternion, p.body_name)
        if self._prepare is not None:
            self._prepare(spec, scene)
        self.scene = scene
        self.model = physics.compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        self.drive = hand.HandDrive(self.model, self.data)
        m = self.model
        self._arm_qadr = np.array([m.joint(n).qposadr[0] for n in ARM_JOINTS])
        self._arm_dadr = np.array([m.joint(n).dofadr[0] for n in ARM_JOINTS])
        self._arm_act = np.array([m.actuator(f"{n}_motor").id for n in ARM_JOINTS])
        self._site = m.site(SAFETY_SITE).id
        self._objects = {p.obj.name: p.body_name for p in scene.objects}
        self._torques = np.zeros(params.N_JOINTS)
        self.reset_state()

    # --- state ------------------------------------------------------------------------------------

    def reset(self, scene: Scene | None = None, q: np.ndarray | None = None) -> None:
        """Start over with a new scene (rebuilds the model) or the current one; arm at q."""
        with self.lock:
            if scene is not None:
                self._clock_offset += self.data.time
                self.data.time = 0.0
                self._build(scene)
            self.reset_state(q)

    def reset_state(self, q: np.ndarray | None = None) -> None:
        """Objects back to the scene's poses, the arm at q (default WAM_HOME) braked, hand open."""
        q = params.WAM_HOME if q is None else np.asarray(q, dtype=float)
        if q.shape != (params.N_JOINTS,) or not np.all(np.isfinite(q)):
            raise CommandError(f"arm configuration must be {params.N_JOINTS} finite angles")
        with self.lock:
            self._clock_offset += self.data.time
            mujoco.mj_resetData(self.model, self.data)
            self.data.qpos[self._arm_qadr] = q
            self.drive.reset(0.0, 0.0)
            self.set_idle(braked=True)
            mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self.data.time)

    def clock(self) -> float:
        """Simulated time since the world was made, s; unlike `time`, a reset does not rewind it."""
        with self.lock:
            return self._clock_offset + float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance the physics n steps of TIMESTEP, the hand drive updated every step; the lock
        is taken per step, so readers and the CAN thread get in between."""
        dt = self.model.opt.timestep
        for _ in range(n):
            with self.lock:
                self.drive.update(dt)
                mujoco.mj_step(self.model, self.data)

    def control_cycle(self) -> None:
        """One host control cycle: advance the physics as `lockstep` says (see the module doc)."""
        s, dt = self.settings, self.model.opt.timestep
        if s.lockstep == "off":
            return
        now = time.monotonic()
        n = self._cycle_steps
        if s.lockstep == "elapsed":
            since = now - self._last_cycle if self.lockstepped else s.control_period
            self._owed += s.realtime_factor * since
            n = min(int(self._owed / dt + 1e-9), MAX_BURST)
            self.skipped += max(0.0, self._owed - (n + 1) * dt) / s.realtime_factor
            self._owed = min(self._owed - n * dt, dt)
        self._last_cycle = now
        self.cycles += 1
        self.step(n)

    @property
    def lockstepped(self) -> bool:
        """True while host control cycles clock the physics."""
        s = self.settings
        idle = s.lockstep_torque_idle if self._torqued else s.lockstep_idle
        return time.monotonic() - self._last_cycle < idle

    def run_realtime(self, stop: StopFlag, factor: float | None = None) -> None:
        """Until `stop` is set: step in real time (times `factor`) unless host control cycles
        clock the physics; skip ahead when more than MAX_LAG behind."""
        factor = self.settings.realtime_factor if factor is None else factor
        dt = self.model.opt.timestep
        wall0, sim0 = time.monotonic(), self.clock()
        while not stop.is_set():
            if self.lockstepped:
                time.sleep(self.settings.lockstep_idle / 4)
                wall0, sim0 = time.monotonic(), self.clock()  # resume from here, no catching up
                continue
            target = sim0 + factor * (time.monotonic() - wall0)
            behind = target - self.clock()
            if behind > MAX_LAG:
                log.warning("physics %.0f ms behind real time; skipping ahead", behind * 1e3)
                self.skipped += behind / factor
                wall0, sim0 = time.monotonic(), self.clock()
                continue
            n = int(behind / dt)
            if n > 0:  # a few steps at a time: the CAN thread's torques land between them
                self.step(min(n, MAX_BURST))
            else:
                time.sleep(dt / 2)

    def object_poses(self) -> dict[str, tuple[Vec3, Quat]]:
        """Ground truth: each object's name -> (position, quaternion [x, y, z, w]) in `base`."""
        with self.lock:
            return {
                n: physics.free_joint_pose(self.model, self.data, b)
                for n, b in self._objects.items()
            }

    # --- JointIO ------------------------------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        """Arm joint angles, shape (7,), radians."""
        with self.lock:
            return np.array(self.data.qpos[self._arm_qadr], dtype=float)

    def joint_velocities(self) -> np.ndarray:
        """Arm joint velocities, shape (7,), rad/s."""
        with self.lock:
            return np.array(self.data.qvel[self._arm_dadr], dtype=float)

    def monitored_speed(self) -> float:
        """Speed (m/s) of the forearm point the safety module watches."""
        vel = np.zeros(6)
        with self.lock:
            mujoco.mj_objectVelocity(
                self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._site, vel, 0
            )
        return float(np.linalg.norm(vel[3:]))

    def set_joint_torques(self, tau: np.ndarray) -> None:
        """Apply joint torques (7,), N m, clipped at the torque limits; releases the brakes."""
        t = np.asarray(tau, dtype=float)
        if t.shape != (params.N_JOINTS,) or not np.all(np.isfinite(t)):
            raise CommandError(f"joint torques must be {params.N_JOINTS} finite values")
        with self.lock:
            self.model.dof_damping[self._arm_dadr] = self.settings.joint_damping
            self.data.ctrl[self._arm_act] = t
            self._torqued = True

    def set_idle(self, braked: bool) -> None:
        """No motor torque; with `braked`, the joints get the shorted windings' damping."""
        with self.lock:
            self.data.ctrl[self._arm_act] = 0.0
            self._torqued = False
            s = self.settings
            self.model.dof_damping[self._arm_dadr] = s.brake_damping if braked else s.joint_damping

    # --- HandIO -------------------------------------------------------------------------------

    def finger_positions(self) -> np.ndarray:
        """Motor angles (4,): F1, F2, F3 (the proximal angle until the TorqueSwitch breaks away,
        then growing with the distal travel, as a motor encoder does) and the spread, radians."""
        with self.lock:
            return self.drive.motor_positions()

    def command_fingers(self, targets: np.ndarray, velocities: np.ndarray) -> None:
        """Drive each hand motor toward targets[i] (rad) at velocities[i] (rad/s); 0 holds."""
        with self.lock:
            self.drive.command(targets, velocities)

    def stop_fingers(self) -> None:
        """Stop every hand motor where it is (a stalled finger keeps its squeeze)."""
        with self.lock:
            self.drive.stop()
