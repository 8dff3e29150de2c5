"""Arm motions for ranked grasps: OMPL PRM or RRTConnect in the WAM's joint space, then straight
Cartesian lines, every segment timed within the WAM's limits (the paper's Table 1, lines 15-20).

For one grasp (`MotionPlanner.plan_grasp`), the hand held at the grasp's spread and preshape from
the pre-grasp on, and at the start's hand shape (`start_hand`, the grasp's when None) on the
transit to it: the executive shapes the hand at the pre-grasp, in free space, where the folded
start pose may leave no room for it (at WAM_HOME most hand shapes put F2 into the J2 housing):

1. the grasp's joints: its own `joints` when given (checked against its palm pose), else the IK
   solution nearest the start;
2. the approach line: palm poses from the grasp back along -z of the palm as far as
   `max_standoff`, IK per pose, each solution the nearest to its neighbour's (J3 kept where it
   can be; a jump larger than `max_joint_step` breaks the line). The hand's own corridor is
   tested with the hand model's rule (`HandCollisionChecker`, ~4 mm of penetration allowed); the
   arm with the padded arm checker against the whole cloud, the hand against the cloud less its
   corridor and the grasped object (see `_near_checker`), so the object does not block its own
   grasp. The pre-grasp is a pose of this line at least APPROACH_DISTANCE back that is clear
   for the transit with both hand shapes (the hand changes shape there);
3. a pinch's descent (grasp.descent > 0): the palm on along +z of the palm by the descent, on a
   minimum-jerk ramp at `descent_speed` on average, the executive closing the hand meanwhile;
   its fingertips slide on the table by design, so it is not checked against the table; then
   the lift from where the descent ends: straight up (base +z) by `lift_height`, checked the same
   way (a pinch's from where it is back at the grasp's height: below it, the hand is closed on
   the object, not open as the checker holds it);
4. the transit, start -> pre-grasp, planned by PRM (its roadmap kept per scene and hand shape
   between queries; its goal the farthest clear pre-grasp, where the space is most open) or
   RRTConnect (any of several pre-grasps) against the whole cloud with the start's hand shape,
   then shortcut;
5. segments: "pre_grasp" (the transit), "approach", a pinch's "descent", "lift", then, for
   placing the object back, "place" (the lift reversed), a pinch's "ascent" (the descent
   reversed), "retreat" (the approach reversed) and "return" (the transit reversed, checked with
   the start's hand shape: the executive restores it before). Closing and opening the hand are
   the driver's hand commands, not segments.
`plan` tries the grasps best first and records why each one it drops was dropped.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.common.ramps import minimum_jerk
from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import hand_model, kinematics, timing
from stair_grasp.grasp_planner.arm_collision import (
    DEFAULT_PADDING,
    OCTREE_RESOLUTION,
    ArmCollisionChecker,
    TableSlab,
    cloud_octree,
    points_outside,
    split_table,
)
from stair_grasp.grasp_planner.errors import PlannerError, SettingsError
from stair_grasp.grasp_planner.transit import PLANNERS, FreeSpace, QueryTime
from stair_grasp.schemas import Grasp, MotionPlan, MotionRequest, TrajectorySegment
from stair_grasp.schemas.grasp import ASCENT_SEGMENT, DESCENT_SEGMENT

log = logging.getLogger(__name__)

#: The transit's hand shapes are rounded to this grid (rad): the fingertips, 12 cm out, move
#: at most 3 mm for half a step, well inside the padding.
HAND_SHAPE_STEP = 0.05
#: Hand shapes (spread, preshape) whose union is the hand when the cloud is cleared of the robot.
_SELF_FILTER_HANDS = ((0.0, 0.0), (0.0, np.pi / 2), (np.pi, np.pi / 2))
#: J3 values (offsets from the grasp's, rad) the straight lines may use: the nearest solution to
#: the previous waypoint's is taken, so J3 stays put unless a joint limit or the reach forbids.
LINE_J3_SPAN = 0.6
_LINE_J3_OFFSETS = np.linspace(-LINE_J3_SPAN, LINE_J3_SPAN, 25)
#: What a radian of J3 costs along a line against one of the other joints' motion: J3 moves only
#: where holding it is not possible. Chosen for the least joint motion alone, J3 stepped across
#: its grid (0.05 rad) between waypoints a centimetre apart, and those kinks slowed the line.
LINE_J3_WEIGHT = 10.0
#: The segments back from the lift, each the reverse of one there: lift, approach, pre_grasp.
BACK_NAMES = ("place", "retreat", "return")

#: How many query times `MotionPlanner.queries` keeps.
QUERIES_KEPT = 1000


class MotionError(PlannerError):
    """A motion request that cannot be served as asked (bad start, bad scene)."""


class GraspRejectedError(MotionError):
    """One grasp for which no motion was found; the message says why."""


@dataclass(frozen=True)
class MotionSettings:
    """How motions are planned; distances in metres, angles in radians, times in seconds."""

    padding: float = DEFAULT_PADDING
    hand_table_padding: float = 0.005
    prm_neighbors: int = 6
    max_standoff: float = 0.15
    goal_stride: int = 3
    max_goals: int = 4
    line_step: float = 0.01
    max_joint_step: float = 0.2
    lift_clearance_radius: float = 0.12
    self_filter_margin: float = 0.03
    roadmaps: int = 4
    dt: float = timing.DEFAULT_DT
    max_velocity: tuple[float, ...] = tuple(params.WAM_MAX_VELOCITY)
    max_acceleration: tuple[float, ...] = tuple(params.WAM_MAX_ACCELERATION)
    #: A pinch's mean speed (m/s) while the hand closes, as in the lift tester's pinches that the
    #: pinch classifier learnt from.
    descent_speed: float = params.PINCH_DESCENT_SPEED

    def __post_init__(self) -> None:
        steps = (self.line_step, self.max_joint_step, self.dt, self.descent_speed)
        limits = (*self.max_velocity, *self.max_acceleration)
        if min(steps) <= 0.0 or len(limits) != 2 * params.N_JOINTS or min(limits) <= 0.0:
            raise SettingsError(
                "motion line_step, max_joint_step, dt, descent_speed and each joint's velocity "
                "and acceleration limit must be > 0"
            )
        if min(self.prm_neighbors, self.roadmaps, self.goal_stride, self.max_goals) < 1:
            raise SettingsError(
                "motion prm_neighbors, roadmaps, goal_stride and max_goals must be >= 1"
            )


@dataclass
class _Scene:
    key: object
    points: np.ndarray
    table: TableSlab | np.ndarray | None  # the arm's: a slab, or the plane if none was seen
    octree: object
    hand: hand_model.HandCollisionChecker
    free: OrderedDict[tuple[float, float], FreeSpace] = field(default_factory=OrderedDict)


#: How far (rad) a start may lie outside the joint limits (encoder noise at a limit): clipped.
START_LIMIT_SLACK = 0.01


def checked_start(start: np.ndarray) -> np.ndarray:
    """The start joints (7,), clipped into the limits; MotionError if they are far outside."""
    q = np.asarray(start, dtype=float)
    if q.shape != (params.N_JOINTS,) or not np.all(np.isfinite(q)):
        raise MotionError(f"the start must be 7 finite joint angles, got shape {q.shape}")
    lo, hi = params.WAM_LOWER - START_LIMIT_SLACK, params.WAM_UPPER + START_LIMIT_SLACK
    out = np.flatnonzero((q < lo) | (q > hi))
    if len(out):
        joints = ", ".join(f"J{j + 1}={q[j]:.3f}" for j in out)
        raise MotionError(f"the start is outside the joint limits: {joints}")
    return np.asarray(np.clip(q, params.WAM_LOWER, params.WAM_UPPER))


def checked_hand(hand: np.ndarray) -> tuple[float, float]:
    """A hand shape [spread, preshape] clipped into the hand's ranges (encoder noise at an end);
    MotionError if it is not two finite angles or far outside them."""
    h = np.asarray(hand, dtype=float)
    if h.shape != (2,) or not np.all(np.isfinite(h)):
        raise MotionError(f"the start hand must be 2 finite angles, got {h}")
    spread, preshape = (float(v) for v in h)
    for name, v, (lo, hi) in (
        ("spread", spread, params.SPREAD_RANGE),
        ("preshape", preshape, params.PRESHAPE_RANGE),
    ):
        if not lo - START_LIMIT_SLACK <= v <= hi + START_LIMIT_SLACK:
            raise MotionError(f"the start hand's {name} {v:.3f} rad is outside [{lo}, {hi}]")
    return (
        float(np.clip(spread, *params.SPREAD_RANGE)),
        float(np.clip(preshape, *params.PRESHAPE_RANGE)),
    )


def palm_matrix(grasp: Grasp) -> np.ndarray:
    """The grasp's palm pose as a 4x4 matrix in `base`."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(grasp.palm_pose.quaternion, float)).as_matrix()
    T[:3, 3] = grasp.palm_pose.position
    return T


def _shifted(T: np.ndarray, offsets: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Poses (K, 4, 4): T translated by each offset along `axis` (3,) given in `base`."""
    poses = np.repeat(T[None], len(offsets), axis=0)
    poses[:, :3, 3] += offsets[:, None] * axis[None]
    return poses


class MotionPlanner:
    """Plans arm motions for grasps in the current scene (see the module docstring)."""

    def __init__(self, settings: MotionSettings | None = None) -> None:
        self.settings = settings or MotionSettings()
        self._scene: _Scene | None = None
        self._lock = threading.RLock()
        #: The latest OMPL queries, oldest first.
        self.queries: deque[QueryTime] = deque(maxlen=QUERIES_KEPT)

    # ------------------------------------------------------------------------------- scene

    def set_scene(
        self,
        points: np.ndarray,
        table_plane: np.ndarray | None,
        key: object,
        arm_joints: np.ndarray | None = None,
    ) -> None:
        """Use this scene (cloud (N, 3) in `base`, table plane or None) from now on; points
        that are not finite are dropped, and with `arm_joints` (7,), the arm's joints when the
        cloud was seen, so are the points on the robot itself (within `self_filter_margin` of
        its shapes, whatever the hand's shape). The arm meets the table as a slab as wide as
        the cloud's points on its plane show it (`table_slab`; the plane's whole half-space if
        none is seen), the hand near its grasp the plane's half-space.

        Roadmaps are kept while `key` stays the same (the same scene) and dropped when it changes.
        """
        with self._lock:
            if self._scene is not None and self._scene.key == key:
                return
            pts = np.asarray(points, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 3:
                raise MotionError(f"scene points must have shape (N, 3), got {pts.shape}")
            pts = pts[np.all(np.isfinite(pts), axis=1)]  # sensors' missing returns
            plane = None if table_plane is None else np.asarray(table_plane, float)
            if plane is not None and (
                plane.shape != (4,) or not np.all(np.isfinite(plane)) or not plane[:3].any()
            ):
                raise MotionError(f"table_plane must be (a, b, c, d), normal non-zero: {plane}")
            on_robot = 0
            if arm_joints is not None:  # before the table's extent: the robot is no table
                q = checked_start(arm_joints)
                mask = np.zeros(len(pts), dtype=bool)
                for shape in _SELF_FILTER_HANDS:
                    checker = ArmCollisionChecker(None, None, *shape)
                    mask |= checker.on_robot(pts, q, self.settings.self_filter_margin)
                pts, on_robot = pts[~mask], int(mask.sum())
            table: TableSlab | np.ndarray | None = None
            if plane is not None:
                pts, table = split_table(pts, plane)
                if not isinstance(table, TableSlab):
                    log.warning("no point on the table plane: the arm stays above it everywhere")
            halfspaces = None if plane is None else np.array([[*plane[:3], -plane[3]]])
            self._scene = _Scene(
                key=key,
                points=pts,
                table=table,
                octree=cloud_octree(pts),
                hand=hand_model.HandCollisionChecker(pts, halfspaces),
            )
            log.info(
                "motion scene %s: %d points above the table (%d on the robot dropped), "
                "table %s, roadmaps cleared",
                key,
                len(pts),
                on_robot,
                _describe(table),
            )

    @property
    def scene_key(self) -> object:
        """The key of the scene planned in (None before the first)."""
        with self._lock:
            return None if self._scene is None else self._scene.key

    @property
    def transit_checks(self) -> int:
        """State validity checks run for transits in the current scene (its kept roadmaps)."""
        with self._lock:
            scene = self._scene
            return 0 if scene is None else sum(f.checker.checks for f in scene.free.values())

    def _free(self, scene: _Scene, spread: float, preshape: float) -> FreeSpace:
        """The transit problem for the hand shape nearest (spread, preshape) on a grid of
        HAND_SHAPE_STEP: grasps of nearly the same shape share one roadmap."""
        step = HAND_SHAPE_STEP
        key = (
            float(np.clip(round(spread / step) * step, *params.SPREAD_RANGE)),
            float(np.clip(round(preshape / step) * step, *params.PRESHAPE_RANGE)),
        )
        if key in scene.free:
            scene.free.move_to_end(key)
            return scene.free[key]
        checker = ArmCollisionChecker(
            scene.octree,
            scene.table,
            *key,
            padding=self.settings.padding,
            hand_table_padding=self.settings.hand_table_padding,
        )
        scene.free[key] = free = FreeSpace(checker, self.settings.prm_neighbors)
        while len(scene.free) > self.settings.roadmaps:
            scene.free.popitem(last=False)
        return free

    # ------------------------------------------------------------------------------- lines

    def _follow(self, poses: np.ndarray, q_from: np.ndarray) -> tuple[np.ndarray, int]:
        """IK along palm poses (K, 4, 4) continuing from q_from: joints (k, 7) of the first k poses
        reached continuously, and k. J3 may move within LINE_J3_SPAN of q_from's."""
        q, valid = kinematics.ik_palm(poses, redundancy=q_from[2] + _LINE_J3_OFFSETS)
        path, prev = [], np.asarray(q_from, float)
        for k in range(len(poses)):
            j3_moved = np.abs(q[k, :, 2] - prev[2])
            moved = np.linalg.norm(q[k] - prev, axis=1) + LINE_J3_WEIGHT * j3_moved
            cost = np.where(valid[k], moved, np.inf)
            best = int(np.argmin(cost))
            if not np.isfinite(cost[best]) or np.max(np.abs(q[k, best] - prev)) > (
                self.settings.max_joint_step
            ):
                break
            prev = q[k, best]
            path.append(prev)
        return np.array(path).reshape(-1, params.N_JOINTS), len(path)

    def _grasp_joints(self, grasp: Grasp, T: np.ndarray, start: np.ndarray) -> np.ndarray:
        if grasp.joints is not None:
            q = np.asarray(grasp.joints, float)
            if not np.all(np.isfinite(q)):
                raise GraspRejectedError("its joints are not finite")
            if np.any(q < params.WAM_LOWER) or np.any(q > params.WAM_UPPER):
                raise GraspRejectedError("its joints are outside the joint limits")
            reached = model.fk_palm(model.arm_model(), q).homogeneous
            if np.linalg.norm(reached[:3, 3] - T[:3, 3]) > 0.005 or not np.allclose(
                reached[:3, :3], T[:3, :3], atol=0.01
            ):
                raise GraspRejectedError("its joints do not put the palm at its pose")
            return q
        q, found = kinematics.choose_solution(*kinematics.ik_palm(T), reference=start)
        if not found[0]:
            raise GraspRejectedError("no IK for the grasp pose")
        return np.asarray(q[0])

    # ------------------------------------------------------------------------------- one grasp

    def plan_grasp(
        self,
        start: np.ndarray,
        grasp: Grasp,
        planner: str = "prm",
        timeout: float = 1.0,
        lift_height: float = 0.20,
        start_hand: np.ndarray | None = None,
    ) -> list[TrajectorySegment]:
        """The segments for one grasp from joints `start` (7,), the hand at `start_hand`
        ([spread, preshape], None: the grasp's) until the pre-grasp; raises GraspRejectedError."""
        with self._lock:
            if self._scene is None:
                raise MotionError("no scene to plan in")
            if planner not in PLANNERS:
                raise MotionError(f"unknown planner {planner!r}, expected one of {PLANNERS}")
            hand = None if start_hand is None else checked_hand(start_hand)
            return self._plan_grasp(self._scene, start, grasp, planner, timeout, lift_height, hand)

    def _plan_grasp(
        self,
        scene: _Scene,
        start: np.ndarray,
        grasp: Grasp,
        planner: str,
        timeout: float,
        lift_height: float,
        start_hand: tuple[float, float] | None,
    ) -> list[TrajectorySegment]:
        cfg = self.settings
        # The message allows a hair beyond the ranges; the hand model does not.
        spread = float(np.clip(grasp.spread, *params.SPREAD_RANGE))
        preshape = float(np.clip(grasp.preshape, *params.PRESHAPE_RANGE))
        T = palm_matrix(grasp)
        q_grasp = self._grasp_joints(grasp, T, start)
        free = self._free(scene, spread, preshape)  # the hand from the pre-grasp on
        transit = free if start_hand is None else self._free(scene, *start_hand)
        if not transit.checker.is_valid(start):
            raise GraspRejectedError(f"the start {transit.checker.why_invalid(start)}")

        # The approach line, from the grasp backwards as far as max_standoff; the transit may end
        # on any of its clear poses from APPROACH_DISTANCE back (a PRM finds an open one easier).
        n_min = int(np.ceil(params.APPROACH_DISTANCE / cfg.line_step))
        offsets = np.arange(0, int(np.ceil(cfg.max_standoff / cfg.line_step)) + 1) * cfg.line_step
        back, reached = self._follow(_shifted(T, -offsets, T[:3, 2]), q_grasp)
        if reached <= n_min:
            raise GraspRejectedError(
                f"no IK for pre-grasp ({offsets[reached] * 100:.0f} cm back along the approach)"
            )
        clear = self._hand_clear(scene, T, spread, preshape, float(offsets[reached - 1]))
        if clear < 0.0:
            raise GraspRejectedError("the hand collides with the scene at the grasp")
        if clear < offsets[n_min]:
            raise GraspRejectedError(
                f"the hand is clear of the scene only {clear * 100:.1f} cm back from the grasp"
            )
        n_max = int(np.flatnonzero(offsets[:reached] <= clear + 1e-9)[-1])
        near = self._near_checker(scene, T, spread, preshape, float(offsets[n_max]))
        n_line = next(
            (k for k in range(n_max) if not near.motion_valid(back[k], back[k + 1])), n_max
        )
        if n_line < n_min:
            why = near.why_invalid(back[n_line + 1]) or "collides between two waypoints"
            raise GraspRejectedError(f"the approach {why}")
        ends = [
            k
            for k in range(n_min, n_line + 1)
            if free.checker.is_valid(back[k]) and transit.checker.is_valid(back[k])
        ]
        if not ends:
            why = free.checker.why_invalid(back[n_min]) or transit.checker.why_invalid(back[n_min])
            raise GraspRejectedError(f"pre-grasp {why}")
        ends = ends[:: cfg.goal_stride][: cfg.max_goals]

        # A pinch's descent along the approach, then the lift from its end, straight up.
        descent, lifted_from = np.asarray(q_grasp)[None], T
        duration = grasp.descent / cfg.descent_speed
        if grasp.descent > 0.0:
            steps = max(2, int(np.ceil(duration / cfg.dt)) + 1)
            down = grasp.descent * minimum_jerk(np.linspace(0.0, 1.0, steps))
            descent, reached = self._follow(_shifted(T, down, T[:3, 2]), q_grasp)
            if reached < steps:
                raise GraspRejectedError(
                    f"no IK for the descent beyond {down[reached - 1] * 100:.1f} cm"
                )
            lifted_from = _shifted(T, down[-1:], T[:3, 2])[0]
        lift_offsets = np.linspace(
            0.0, lift_height, max(2, int(np.ceil(lift_height / cfg.line_step)) + 1)
        )
        lift, reached = self._follow(
            _shifted(lifted_from, lift_offsets, np.array([0.0, 0.0, 1.0])), descent[-1]
        )
        if reached < len(lift_offsets):
            raise GraspRejectedError(
                f"no IK for the lift beyond {lift_offsets[reached - 1] * 100:.0f} cm"
            )
        # A pinch's hand is closed on the object below the grasp's height, not open as the
        # checker holds it (its open fingertips would be in the table): checked from there up.
        below = grasp.descent * max(0.0, -float(T[2, 2]))
        self._check_line(near, lift[int(np.searchsorted(lift_offsets, below - 1e-9)) :], "lift")

        # The transit. OMPL's PRM adds every goal after the first from a thread of its own,
        # which cannot call a Python checker while the planner holds the interpreter: it gets
        # one goal, the farthest back (the most open), RRTConnect all of them.
        goals = ends if planner == "rrtconnect" else ends[-1:]
        path, query = transit.solve(planner, start, back[goals], timeout)
        self.queries.append(query)
        log.info(
            "%s query %.1f ms, solved %s, %d milestones",
            planner,
            query.seconds * 1e3,
            query.solved,
            query.milestones,
        )
        if path is None:
            raise GraspRejectedError(f"{planner.upper()} found no path in {timeout:.1f} s")
        n_pre = goals[int(np.argmin(np.linalg.norm(back[goals] - path[-1], axis=1)))]
        approach = back[: n_pre + 1][::-1]
        vmax, amax = np.array(cfg.max_velocity), np.array(cfg.max_acceleration)
        there = [
            timing.timed_segment(name, w, vmax, amax, cfg.dt)
            for name, w in (("pre_grasp", path), ("approach", approach), ("lift", lift))
        ]
        back_names = list(BACK_NAMES)
        if grasp.descent > 0.0:
            times = np.linspace(0.0, duration, len(descent))
            there.insert(2, TrajectorySegment(name=DESCENT_SEGMENT, times=times, positions=descent))
            back_names.insert(1, ASCENT_SEGMENT)
        pairs = zip(there[::-1], back_names, strict=True)
        return there + [timing.reversed_segment(seg, name) for seg, name in pairs]

    @staticmethod
    def _hand_clear(
        scene: _Scene, T: np.ndarray, spread: float, preshape: float, farthest: float
    ) -> float:
        """How far back along the approach (up to `farthest`) the open hand stays clear of the
        scene by the hand model's rule: the offset before its first collision (-SWEEP_STEP if it
        collides at the grasp)."""
        steps = int(np.ceil(farthest / hand_model.SWEEP_STEP)) + 1
        last = -hand_model.SWEEP_STEP
        for offset in np.linspace(0.0, farthest, steps):
            if scene.hand.collides(_shifted(T, np.array([-offset]), T[:3, 2])[0], spread, preshape):
                return last
            last = float(offset)
        return last

    def _near_checker(
        self, scene: _Scene, T: np.ndarray, spread: float, preshape: float, standoff: float
    ) -> ArmCollisionChecker:
        """The checker for the approach and the lift. The arm's links meet the whole cloud; the
        hand's boxes meet it less the hand's corridor (the box around the open hand from the
        stand-off to the grasp, which the hand model's own rule has checked, and the region the
        closing fingers sweep) and less the grasped object's column (the points within
        `lift_clearance_radius` of the grasp centre, horizontally, above it less that radius),
        which rises with the hand. The hand must not touch the table (no padding: the grasp
        brings the fingertips close to it)."""
        cfg = self.settings
        corners = _box_corners(spread, preshape)
        margin = cfg.padding + 2 * OCTREE_RESOLUTION
        lower = corners.min(axis=0) - margin - np.array([0.0, 0.0, standoff])
        upper = corners.max(axis=0) + margin
        pts = points_outside(scene.points, T, lower, upper)
        local = hand_model.points_in_palm_frame(pts, T)
        pts = pts[~hand_model.points_in_grasp_region(local, spread, preshape)]
        centre = T[:3, 3] + T[:3, 2] * hand_model.fingertip_reach(preshape) / 2
        horizontal = np.linalg.norm(pts[:, :2] - centre[:2], axis=1)
        above = pts[:, 2] > centre[2] - cfg.lift_clearance_radius
        pts = pts[~((horizontal < cfg.lift_clearance_radius) & above)]
        return ArmCollisionChecker(
            scene.octree,
            scene.table,
            spread,
            preshape,
            hand_points=pts,
            padding=cfg.padding,
            hand_table_padding=0.0,
        )

    @staticmethod
    def _check_line(checker: ArmCollisionChecker, path: np.ndarray, name: str) -> None:
        for a, b in itertools.pairwise(path):
            if not checker.motion_valid(a, b):
                why = checker.why_invalid(b) or "collides between two waypoints"
                raise GraspRejectedError(f"the {name} {why}")

    # ------------------------------------------------------------------------------- fallback

    def plan(self, request: MotionRequest) -> MotionPlan:
        """Try the request's grasps best first; the first one planned wins (Table 1, 15-20)."""
        t0 = time.perf_counter()
        rejections: list[str] = []
        try:
            start = checked_start(request.start)
            if request.start_hand is not None:
                checked_hand(request.start_hand)
        except MotionError as exc:
            return MotionPlan(request_id=request.request_id, reason=str(exc))
        for grasp in sorted(request.grasps, key=lambda g: g.rank):
            try:
                segments = self.plan_grasp(
                    start,
                    grasp,
                    request.planner,
                    request.timeout,
                    request.lift_height,
                    request.start_hand,
                )
            except GraspRejectedError as exc:
                rejections.append(f"grasp {grasp.rank}: {exc}")
                continue
            except MotionError as exc:
                return MotionPlan(
                    request_id=request.request_id,
                    rejections=rejections,
                    reason=str(exc),
                    planning_time=time.perf_counter() - t0,
                )
            return MotionPlan(
                request_id=request.request_id,
                grasp=grasp,
                segments=segments,
                rejections=rejections,
                planning_time=time.perf_counter() - t0,
            )
        reason = "no grasps to plan" if not request.grasps else "no grasp could be planned"
        return MotionPlan(
            request_id=request.request_id,
            rejections=rejections,
            reason=reason,
            planning_time=time.perf_counter() - t0,
        )


def _describe(table: TableSlab | np.ndarray | None) -> str:
    if table is None:
        return "none"
    if isinstance(table, TableSlab):
        lo, hi = table.top_corners.min(axis=0), table.top_corners.max(axis=0)
        return f"top x {lo[0]:.2f}..{hi[0]:.2f} m, y {lo[1]:.2f}..{hi[1]:.2f} m"
    return "a half-space (no point on its plane)"


def _box_corners(spread: float, preshape: float) -> np.ndarray:
    """The corners (56, 3) of the open hand's boxes in the palm frame."""
    signs = model.BOX_CORNER_SIGNS
    half, poses = hand_model.box_half_extents(), hand_model.box_poses(spread, preshape)
    local = signs[None] * half[:, None, :]
    return np.asarray(
        (np.einsum("kij,kcj->kci", poses[:, :3, :3], local) + poses[:, None, :3, 3]).reshape(-1, 3)
    )
