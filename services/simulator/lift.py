"""The lift tester: a floating BarrettHand tries a grasp on a scene in MuJoCo and says if it held.

One trial (conventions.md): the open hand (fingers at the grasp's preshape, its spread) starts
APPROACH_DISTANCE back along -z of the palm pose and moves along +z to it; the fingers close
until each stalls (no progress for stall_time, like a puck's TSTOP) and the TorqueSwitch lets a
blocked finger's distal link curl on; the hand lifts 20 cm straight up and holds 1 s. Success: the
object the hand touched most hangs more than success_clearance above the table and still touches
the hand at the end.
A hand that, open at the pose or at the start of the approach, presses more than
collision_tolerance into the table or an object fails at once.
A pinch (a trial's `descent` > 0, grasp JSON version 2; version 1's grasps hold the palm still)
moves the palm on along +z while the fingers close, on a minimum-jerk ramp at descent_speed on
average, by at most `descent`, and the lift starts where it stopped.

The hand's root `bh_palm` (the palm frame itself) is a free body welded to a mocap target that
moves along the trial's path; gravity is compensated on the hand, so the weld carries only what
the hand touches. (A hand that is itself a mocap body teleports with zero velocity, and MuJoCo's
velocity-level friction then lets objects slip through its fingers.) A LiftTester compiles a
scene once and runs any number of trials on it, each from the same initial state: the results
are deterministic.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.common.ramps import minimum_jerk
from stair_grasp.common.robot import params
from stair_grasp.common.robot.urdf import hand_urdf
from stair_grasp.schemas.grasp import MAX_DESCENT
from stair_grasp.simulator import hand, physics
from stair_grasp.simulator.errors import CommandError, SceneError
from stair_grasp.simulator.pucks_hand import FINGER_SPEED
from stair_grasp.simulator.scenes import PlacedObject, Scene
from stair_grasp.simulator.shapes import Point

HAND_FREE_JOINT = "bh_float"
#: While lifting and holding, the object is looked for every LOST_CHECK_EVERY physics steps; not
#: touching the hand LOST_CHECKS times in a row ends the trial early (it can only be "dropped").
LOST_CHECK_EVERY = 25
LOST_CHECKS = 3
HAND_TARGET_BODY = "bh_target"
#: The weld between the hand and its target, critically damped, as compliant as the arm that
#: carries the hand: a weld of time constant tau on the hand's 1.25 kg is a spring of about
#: m / tau^2, 1 mm/N at 0.035 s, as the WAM's palm yields sideways (J Kp^-1 J^T at a grasp over
#: the table, libbarrett's gains: 0.8-1.0 mm/N sideways, 0.2 mm/N up). A stiff weld (0.004 s)
#: let pinches press the fingertips into the table as no arm would: 19 of 23 marker and spatula
#: pinches lifted in the tester and none through the whole system (docs/measurements.md).
WELD_SOLREF = (0.035, 1.0)


@dataclass(frozen=True)
class LiftSettings:
    """Speeds, distances and thresholds of a lift trial (SI units)."""

    approach_distance: float = params.APPROACH_DISTANCE
    approach_speed: float = 0.25
    close_speed: float = FINGER_SPEED  # rad/s of each finger motor, as the hand's pucks close
    close_target: float = params.PROXIMAL_RANGE[1] + params.DISTAL_RANGE[1]
    descent_speed: float = params.PINCH_DESCENT_SPEED  # m/s of a pinch's palm while closing
    stall_time: float = 0.05
    stall_progress: float = 0.002  # rad: less than this in stall_time is a stall
    max_close_time: float = 2.0
    lift_height: float = 0.20
    lift_speed: float = 0.4
    hold_time: float = 1.0
    success_clearance: float = 0.10  # the object's lowest point above the table top, m
    collision_tolerance: float = params.COLLISION_TOLERANCE

    def __post_init__(self) -> None:
        if not self.descent_speed > 0.0:
            raise CommandError("descent_speed must be > 0 m/s")


@dataclass(frozen=True)
class LiftResult:
    """The outcome of one trial.

    reason: "lifted" on success; otherwise "invalid_grasp", "collision_at_pose",
    "collision_at_approach", "nothing_grasped" or "dropped".
    """

    success: bool
    reason: str
    object_name: str | None = None
    rise: float = 0.0  # how far the grasped object rose, m
    finger_positions: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    sim_time: float = 0.0
    wall_time: float = 0.0
    penetration: float = 0.0  # deepest hand contact in the collision checks, m
    contacts: int = 0  # hand-object contacts at the end
    extra: dict[str, float] = field(default_factory=dict)


def _scene_of(scene_or_objects: Scene | Sequence[PlacedObject]) -> Scene:
    if isinstance(scene_or_objects, Scene):
        return scene_or_objects
    objs = tuple(scene_or_objects)
    if not all(isinstance(o, PlacedObject) for o in objs):
        raise SceneError("lift_trial takes a Scene or a sequence of PlacedObject")
    return Scene(objs)


class LiftTester:
    """A compiled scene with a floating hand; `trial` runs one grasp from the initial state."""

    def __init__(
        self, scene_or_objects: Scene | Sequence[PlacedObject], settings: LiftSettings | None = None
    ) -> None:
        self.scene = _scene_of(scene_or_objects)
        self.settings = settings or LiftSettings()
        spec = mujoco.MjSpec.from_string(hand_urdf())
        physics.keep_urdf_inertia(spec)
        physics.apply_options(spec)
        _float_hand(spec)
        hand.add_hand_actuators(spec)
        physics.add_table(spec, self.scene.table)
        for p in self.scene.objects:
            physics.add_object(spec, p.obj, p.position, p.quaternion, p.body_name)
        self.model = physics.compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        self.drive = hand.HandDrive(self.model, self.data)
        m = self.model
        hand_bodies = {m.body(n).id for n in (hand.PALM_BODY, *hand.FINGER_BODIES)}
        self._hand_geom = np.isin(m.geom_bodyid, list(hand_bodies))
        self._obj_bodies = [m.body(p.body_name).id for p in self.scene.objects]
        self._obj_of_geom = np.full(m.ngeom, -1)
        for k, b in enumerate(self._obj_bodies):
            self._obj_of_geom[m.geom_bodyid == b] = k
        self._obj_qadr = [m.jnt_qposadr[m.body_jntadr[b]] for b in self._obj_bodies]
        self._hand_qadr = int(m.jnt_qposadr[m.joint(HAND_FREE_JOINT).id])

    # --- one trial ----------------------------------------------------------------------------

    def trial(
        self, palm_pose: np.ndarray, spread: float, preshape: float, descent: float = 0.0
    ) -> LiftResult:
        """Try one grasp: palm_pose (4, 4) in `base`, spread in [0, pi], preshape in [0, 2.44],
        descent (m, >= 0) the palm moves on while the fingers close."""
        t0 = time.perf_counter()
        T = np.asarray(palm_pose, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CommandError("palm_pose must be a finite (4, 4) homogeneous transform")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise CommandError("palm_pose's rotation is not orthonormal and right-handed")
        if not 0.0 <= descent <= MAX_DESCENT:
            raise CommandError(f"descent must be in [0, {MAX_DESCENT}] m (grasp JSON version 2)")
        if not (params.SPREAD_RANGE[0] <= spread <= params.SPREAD_RANGE[1]):
            return self._result(False, "invalid_grasp", t0, extra={"spread": spread})
        if not (params.PRESHAPE_RANGE[0] <= preshape <= params.PRESHAPE_RANGE[1]):
            return self._result(False, "invalid_grasp", t0, extra={"preshape": preshape})
        s = self.settings
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.drive.reset(preshape, spread)
        quat = Rotation.from_matrix(R).as_quat(scalar_first=True)
        d.mocap_quat[0] = quat
        d.qpos[self._hand_qadr + 3 : self._hand_qadr + 7] = quat
        start = T[:3, 3] - s.approach_distance * R[:, 2]
        for pos, reason in ((T[:3, 3], "collision_at_pose"), (start, "collision_at_approach")):
            depth = self._penetration_at(pos)
            if depth > s.collision_tolerance:
                return self._result(False, reason, t0, penetration=depth)
        z0 = np.array([d.qpos[a + 2] for a in self._obj_qadr])

        # approach along +z of the palm
        n = max(1, round(s.approach_distance / s.approach_speed / self._dt))
        for k in range(1, n + 1):
            self._control_step(start + (T[:3, 3] - start) * minimum_jerk(k / n))
        # close until every finger stalls
        closed = self._close(T[:3, 3], R[:, 2] * descent)
        touched = self._touch_counts()
        if touched.max(initial=0) == 0:
            return self._result(False, "nothing_grasped", t0)
        target = int(np.argmax(touched))
        # lift straight up, then hold
        top = closed + np.array([0.0, 0.0, s.lift_height])
        n = max(1, round(s.lift_height / s.lift_speed / self._dt))
        path = [closed + (top - closed) * minimum_jerk(k / n) for k in range(1, n + 1)]
        path += [top] * round(s.hold_time / self._dt)
        untouched = 0
        for k, pos in enumerate(path):
            self._control_step(pos)
            if k % LOST_CHECK_EVERY == 0:  # the hand let go: the trial has failed already
                untouched = 0 if self._touch_counts()[target] else untouched + 1
                if untouched >= LOST_CHECKS:
                    break
        adr = self._obj_qadr[target]
        rise = float(d.qpos[adr + 2] - z0[target])
        placed = self.scene.objects[target]
        R = Rotation.from_quat(d.qpos[adr + 3 : adr + 7], scalar_first=True).as_matrix()
        clearance = float(placed.obj.bounds(R)[0, 2] + d.qpos[adr + 2] - self.scene.table.top_z)
        contacts = int(self._touch_counts()[target])
        ok = clearance > s.success_clearance and contacts > 0
        return self._result(
            ok,
            "lifted" if ok else "dropped",
            t0,
            placed.obj.name,
            rise,
            contacts=contacts,
            extra={"clearance": clearance},
        )

    @property
    def _dt(self) -> float:
        return float(self.model.opt.timestep)

    def _control_step(self, palm_pos: np.ndarray) -> None:
        """One physics step, the hand's target and the finger drive moved first, as the world
        moves the arm-driven hand (world.py): a target moved only every few steps jerks the hand
        up in jumps, and grasps that the arm holds slip out."""
        self.data.mocap_pos[0] = palm_pos
        self.drive.update(self._dt)
        mujoco.mj_step(self.model, self.data)

    def _close(self, palm_pos: np.ndarray, descent: np.ndarray) -> np.ndarray:
        """Close the fingers until each stalls, the palm moving on from palm_pos by at most the
        vector `descent` (zero: held still); where the palm ended."""
        s, drive = self.settings, self.drive
        targets = np.array([s.close_target] * 3 + [drive.setpoint[3]])
        speeds = np.array([s.close_speed] * 3 + [0.0])
        drive.command(targets, speeds)
        window = max(1, round(s.stall_time / self._dt))
        history = [drive.motor_positions()[:3]]
        pos, length = palm_pos, float(np.linalg.norm(descent))
        for k in range(1, round(s.max_close_time / self._dt) + 1):
            if length > 0.0:
                u = min(1.0, s.descent_speed * k * self._dt / length)
                pos = palm_pos + descent * minimum_jerk(u)  # as the arm runs motion.py's
            self._control_step(pos)
            history.append(drive.motor_positions()[:3])
            if len(history) > window:
                moving = history[-1] - history[-1 - window] > s.stall_progress
                if not moving.any():
                    break
                speeds[:3] = np.where(moving, speeds[:3], 0.0)  # a stalled motor stops
                targets[:3] = np.where(moving, targets[:3], drive.setpoint[:3])
                drive.command(targets, speeds)
        drive.stop()
        return pos

    def _penetration_at(self, palm_pos: np.ndarray) -> float:
        """Deepest penetration (m, >= 0) of the hand into anything, the hand placed at palm_pos."""
        self.data.mocap_pos[0] = palm_pos
        self.data.qpos[self._hand_qadr : self._hand_qadr + 3] = palm_pos
        mujoco.mj_forward(self.model, self.data)
        deepest = 0.0
        for c in self.data.contact[: self.data.ncon]:
            if self._hand_geom[c.geom1] != self._hand_geom[c.geom2]:
                deepest = max(deepest, -float(c.dist))
        return deepest

    def _touch_counts(self) -> np.ndarray:
        """Number of hand contacts with each object, shape (n_objects,)."""
        counts = np.zeros(len(self._obj_bodies), dtype=int)
        for c in self.data.contact[: self.data.ncon]:
            for hg, og in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                k = self._obj_of_geom[og]
                if self._hand_geom[hg] and k >= 0:
                    counts[k] += 1
        return counts

    def _result(
        self,
        success: bool,
        reason: str,
        t0: float,
        name: str | None = None,
        rise: float = 0.0,
        penetration: float = 0.0,
        contacts: int = 0,
        extra: dict[str, float] | None = None,
    ) -> LiftResult:
        f1, f2, f3, sp = (float(x) for x in self.drive.motor_positions())
        return LiftResult(
            success,
            reason,
            name,
            rise,
            (f1, f2, f3, sp),
            float(self.data.time),
            time.perf_counter() - t0,
            penetration,
            contacts,
            extra or {},
        )


def pose_matrix(position: Point, quaternion: Sequence[float] | np.ndarray) -> np.ndarray:
    """The (4, 4) palm pose of a grasp's JSON/schema pose: position, quaternion [x, y, z, w]."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quaternion, dtype=float)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def _float_hand(spec: mujoco.MjSpec) -> None:
    """Free the hand's root, weld it to a mocap target and compensate the hand's gravity."""
    palm = spec.body(hand.PALM_BODY)
    palm.add_freejoint(name=HAND_FREE_JOINT)
    spec.worldbody.add_body(name=HAND_TARGET_BODY, mocap=True)
    weld = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD,
        name1=hand.PALM_BODY,
        name2=HAND_TARGET_BODY,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
    )
    weld.data = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    weld.solref = list(WELD_SOLREF)
    for name in (hand.PALM_BODY, *hand.FINGER_BODIES, "bh_f1_spread_link", "bh_f2_spread_link"):
        spec.body(name).gravcomp = 1.0


def lift_trial(
    scene_or_objects: Scene | Sequence[PlacedObject],
    palm_pose: np.ndarray,
    spread: float,
    preshape: float,
    settings: LiftSettings | None = None,
) -> LiftResult:
    """One lift trial on a scene (compiles the scene; use LiftTester or lift_trials for many)."""
    return LiftTester(scene_or_objects, settings).trial(palm_pose, spread, preshape)


def lift_trials(
    scene_or_objects: Scene | Sequence[PlacedObject],
    grasps: Sequence[tuple[np.ndarray, float, float, float]],
    settings: LiftSettings | None = None,
    workers: int = 1,
) -> list[LiftResult]:
    """Many trials on one scene, each (palm_pose, spread, preshape, descent), from the same
    initial state.

    With workers > 1 the grasps are split over that many spawned processes (each compiles the
    scene once); the results are the same as in one process, in the order of `grasps`.
    """
    scene = _scene_of(scene_or_objects)
    jobs = [(np.asarray(T, dtype=float), float(s), float(p), float(d)) for T, s, p, d in grasps]
    if workers <= 1 or len(jobs) < 2:
        tester = LiftTester(scene, settings)
        return [tester.trial(*job) for job in jobs]
    n = min(workers, len(jobs))
    chunks = [jobs[i::n] for i in range(n)]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(n, mp_context=context) as pool:
        parts = list(pool.map(_run_chunk, [scene] * n, [settings] * n, chunks))
    out: list[LiftResult] = [parts[0][0]] * len(jobs)
    for i, part in enumerate(parts):
        out[i::n] = part
    return out


def _run_chunk(
    scene: Scene,
    settings: LiftSettings | None,
    jobs: list[tuple[np.ndarray, float, float, float]],
) -> list[LiftResult]:
    tester = LiftTester(scene, settings)
    return [tester.trial(*job) for job in jobs]
