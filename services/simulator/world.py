"""The simulated robot cell: WAM and BarrettHand, the table and a scene's objects in MuJoCo.

The robot comes from the shared URDF (`stair_grasp.common.robot.urdf.wam_urdf`) through
`mujoco.MjSpec.from_string`; its root `base` is MuJoCo's world origin, so every pose here is in
`base` (DH frame 0 at the shoulder; the mount plate is WAM_BASE_HEIGHT below). Added here:
- seven torque motors on the arm joints, limited only by WAM_TORQUE_LIMITS (the virtual pucks
  send torques; gravity compensation is the driver's job, as on the real arm);
- the hand's actuators and TorqueSwitch drive (hand.py);
- idle brakes: while idle, the arm joints get BRAKE_DAMPING (the shorted windings of real pucks);
- a site 350 mm past the elbow on the forearm, whose speed the safety module watches;
- the table and the scene's objects (physics.py), with the shared contact settings, and a
  ceiling light.
Robot geoms collide with the table and objects but not with each other.

World implements the pucks' JointIO and HandIO protocols (services/simulator/pucks.py). Every
public method takes the world's lock, so the CAN server thread and the physics thread can share it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from stair_grasp.common.robot import params
from stair_grasp.common.robot.urdf import ARM_JOINTS, wam_urdf
from stair_grasp.simulator import hand, physics
from stair_grasp.simulator.errors import CommandError
from stair_grasp.simulator.scenes import Scene
from stair_grasp.simulator.shapes import Quat, Vec3

log = logging.getLogger(__name__)

SAFETY_SITE = "safety_point"
#: Most physics steps run_realtime takes at once when catching up (10 ms).
MAX_BURST = 5
#: The point the safety module watches, on the forearm (link 5), past the elbow.
SAFETY_POINT_DISTANCE = 0.35


@dataclass(frozen=True)
class WorldSettings:
    """Simulation parameters of the arm that are not robot numbers (those are in params)."""

    joint_damping: float = 0.1  # N m s/rad, viscous friction of each arm joint
    joint_armature: float = 0.01  # kg m^2, reflected rotor inertia added to each arm joint
    brake_damping: float = 200.0  # N m s/rad while the pucks are idle
    realtime_factor: float = 1.0  # simulated seconds per wall-clock second in run_realtime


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
        self._build(scene or Scene(()))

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
        for name, limit in zip(ARM_JOINTS, params.WAM_TORQUE_LIMITS, strict=True):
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
                self._build(scene)
            self.reset_state(q)

    def reset_state(self, q: np.ndarray | None = None) -> None:
        """Objects back to the scene's poses, the arm at q (default WAM_HOME) braked, hand open."""
        q = params.WAM_HOME if q is None else np.asarray(q, dtype=float)
        if q.shape != (params.N_JOINTS,) or not np.all(np.isfinite(q)):
            raise CommandError(f"arm configuration must be {params.N_JOINTS} finite angles")
        with self.lock:
            mujoco.mj_resetData(self.model, self.data)
            self.data.qpos[self._arm_qadr] = q
            self.drive.reset(0.0, 0.0)
            self.set_idle(braked=True)
            mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance the physics n steps of TIMESTEP, the hand drive updated every step."""
        with self.lock:
            dt = self.model.opt.timestep
            for _ in range(n):
                self.drive.update(dt)
                mujoco.mj_step(self.model, self.data)

    def run_realtime(self, stop: threading.Event, factor: float | None = None) -> None:
        """Step in real time (times `factor`) until `stop` is set; resynchronise when far behind."""
        factor = self.settings.realtime_factor if factor is None else factor
        wall0, sim0 = time.monotonic(), self.time
        while not stop.is_set():
            target = sim0 + factor * (time.monotonic() - wall0)
            behind = target - self.time
            if behind > 0.1:
                log.warning("physics %.0f ms behind real time; skipping ahead", behind * 1e3)
                wall0, sim0 = time.monotonic(), self.time
                continue
            n = int(behind / self.model.opt.timestep)
            if n > 0:  # a few steps at a time: the CAN thread's torques land between them
                self.step(min(n, MAX_BURST))
            else:
                time.sleep(self.model.opt.timestep / 2)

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

    def set_idle(self, braked: bool) -> None:
        """No motor torque; with `braked`, the joints get the shorted windings' damping."""
        with self.lock:
            self.data.ctrl[self._arm_act] = 0.0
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
