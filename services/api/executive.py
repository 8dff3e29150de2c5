"""The job executive: runs one grasp job at a time through the bus, stage by stage.

perceive (a scene newer than the try, or captured just before the request with the arm still
since; every sensor's if one comes soon) → plan (ranked grasps, then arm motions for them, tried
in order by the planner, the transit checked with the hand as it is) → move (to the pre-grasp,
preshape the hand there, in free space; the approach is guarded: a hand blocked a little early
stays there) → grasp (close until the fingers stall) → lift → verify (fingers still blocked, a
weight in the hand, the object gone from the table) → place (the default: set it down, open,
retreat along the approach, the hand back to its start shape, return) → done. Each stage is timed
into the job; any failure ends it aborted with a reason, a cancel ends it canceled, the arm
holding. A try that misses (the hand closed on nothing or lifted nothing, the object slipped
out) is the one failure tried again, up to the request's `attempts`: recover (whatever the hand
holds set down, the hand opened, backed off, returned) and a new try from perceive, without the
grasps near those that missed. No command is sent twice.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import replace
from typing import Any, TypeVar

import numpy as np

from stair_grasp.api import verify
from stair_grasp.api.arm_link import ArmLink
from stair_grasp.api.errors import (
    ArmOffPlanError,
    GraspMissedError,
    JobAbortedError,
    JobCanceledError,
    JobStateError,
)
from stair_grasp.api.events import JobEvents
from stair_grasp.api.presence import Presence
from stair_grasp.api.retry import untried
from stair_grasp.api.segments import (
    Segments,
    descent_apart,
    index_after,
    off_plan,
    split,
    start_where_the_arm_is,
)
from stair_grasp.api.settings import ExecutiveSettings
from stair_grasp.api.store import JobRow, JobStore
from stair_grasp.api.waiting import POLL, JobGuard, Latest
from stair_grasp.common.bus import Bus, BusError
from stair_grasp.common.robot import params
from stair_grasp.schemas import (
    ArmState,
    Grasp,
    GraspJob,
    GraspList,
    HandCommand,
    Message,
    MotionPlan,
    MotionRequest,
    PlanRequest,
    Pose,
    Scene,
    keys,
)

log = logging.getLogger(__name__)
R = TypeVar("R", bound=Message)

NEEDS = ("perception", "grasp_planner", "arm_driver")


def grasp_from_json(data: dict[str, Any]) -> Grasp:
    """The Grasp message of a stored grasp JSON (conventions.md form)."""
    pose = data["palm_pose"]
    joints = data.get("joints")
    return Grasp(
        rank=data["rank"],
        score=data["score"],
        palm_pose=Pose(
            position=np.array(pose["position"]), quaternion=np.array(pose["quaternion"])
        ),
        spread=data["spread"],
        preshape=data["preshape"],
        joints=None if joints is None else np.array(joints),
        features=dict(data.get("features", {})),
        descent=data.get("descent", 0.0),
    )


class Executive:
    """Queue of accepted jobs, run one at a time on a worker thread."""

    def __init__(
        self,
        bus: Bus,
        store: JobStore,
        events: JobEvents,
        presence: Presence,
        settings: ExecutiveSettings,
    ) -> None:
        self._bus = bus
        self._store = store
        self._events = events
        self._presence = presence
        self._settings = settings
        self._arm = ArmLink(bus, settings)
        self._scenes: Latest[Scene] = Latest()
        bus.subscribe(keys.PERCEPTION_SCENE, Scene, self._scenes.put, queue_size=2)
        self._job_pub = bus.publisher(keys.EXECUTIVE_JOB, GraspJob)
        self._announcements: queue.Queue[JobRow | None] = queue.Queue()
        self._announcer = threading.Thread(target=self._announce, name="job-bus", daemon=True)
        self._calls = ThreadPoolExecutor(max_workers=2, thread_name_prefix="planner-call")
        self._queue: queue.Queue[str] = queue.Queue()
        self._lock = threading.Lock()  # guards read-modify-write of job rows
        self._guards: dict[str, JobGuard] = {}
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run, name="executive", daemon=True)

    # --- the HTTP side ---------------------------------------------------------------------

    def start(self) -> None:
        self._announcer.start()
        self._worker.start()

    def submit(self, job: JobRow) -> None:
        """Queue an accepted job (it runs after those before it)."""
        self._publish(job)
        self._queue.put(job.id)

    def cancel(self, job_id: str) -> JobRow:
        """Cancel a job: at once if it has not started, else stop the arm and end it canceled."""
        with self._lock:
            job = self._store.get(job_id)
            if job.finished:
                raise JobStateError(f"job {job_id} already {job.status}")
            if job.status == "accepted":
                job = self._write(job, status="canceled", reason="canceled before it started")
            elif job.status == "executing":
                job = self._write(job, status="canceling")
            guard = self._guards.get(job_id)
        if guard is not None:
            guard.cancel.set()
        return job

    def close(self) -> None:
        self._stop.set()
        for guard in list(self._guards.values()):
            guard.cancel.set()
        self._worker.join(timeout=5.0)
        self._announcements.put(None)  # after every change the worker made
        if self._announcer.is_alive():
            self._announcer.join(timeout=2.0)
        self._arm.close()
        self._calls.shutdown(wait=False, cancel_futures=True)

    # --- job bookkeeping -------------------------------------------------------------------

    def _write(self, job: JobRow, **changes: Any) -> JobRow:
        job = self._store.update(replace(job, **changes))
        self._publish(job)
        return job

    def _change(self, job_id: str, **changes: Any) -> JobRow:
        """Apply `changes` to the stored job; a cancel in progress keeps status canceling."""
        with self._lock:
            job = self._store.get(job_id)
            if job.status == "canceling" and changes.get("status") == "executing":
                changes.pop("status")
            return self._write(job, **changes)

    def _publish(self, job: JobRow) -> None:
        """Hand the change to SSE streams at once, and to the bus through the announcer thread
        (in order; encoding and sending a GraspJob is kept off the HTTP request's path)."""
        self._events.publish(job)
        self._announcements.put(job)

    def _announce(self) -> None:
        while (job := self._announcements.get()) is not None:
            try:
                self._job_pub.put(
                    GraspJob(
                        id=job.id,
                        status=job.status,
                        stage=job.stage,
                        reason=job.reason,
                        grasp=None if job.grasp is None else grasp_from_json(job.grasp),
                        timings=job.timings,
                        stamp=job.updated,
                    )
                )
            except Exception:  # the bus may be closing; the store and SSE already have it
                log.exception("could not publish job %s on the bus", job.id)

    @contextmanager
    def _stage(self, guard: JobGuard, job_id: str, stage: str) -> Iterator[None]:
        guard.stage = stage
        self._change(job_id, status="executing", stage=stage)
        t0 = time.monotonic()
        try:
            yield
        finally:
            timings = dict(self._store.get(job_id).timings)  # a stage tried again adds up
            timings[stage] = round(timings.get(stage, 0.0) + time.monotonic() - t0, 4)
            self._change(job_id, timings=timings)

    # --- the worker ------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                job_id = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            guard = JobGuard(self._presence, NEEDS)
            with self._lock:
                job = self._store.get(job_id)
                if job.status != "accepted":
                    continue  # canceled while queued
                self._guards[job_id] = guard
                self._write(job, status="executing")
            self._run_job(job, guard)

    def _run_job(self, job: JobRow, guard: JobGuard) -> None:
        log.info("job %s started: %s", job.id, job.request)
        try:
            self._execute(job, guard)
            self._change(job.id, status="succeeded", stage="done", reason="")
            log.info("job %s succeeded", job.id)
        except JobCanceledError:
            if self._stop.is_set():
                reason = f"the API service stopped during {guard.stage or 'start'}; the arm holds"
                self._change(job.id, status="aborted", reason=reason)
            else:
                self._change(job.id, status="canceled", reason="canceled by request; the arm holds")
            log.info("job %s canceled", job.id)
        except JobAbortedError as exc:
            self._change(job.id, status="aborted", reason=str(exc))
            log.warning("job %s aborted at %s: %s", job.id, guard.stage, exc)
        except Exception as exc:  # a bug must not leave the job executing forever
            log.exception("job %s failed", job.id)
            self._arm.stop("executive error")
            self._change(job.id, status="aborted", reason=f"internal error in the executive: {exc}")
        finally:
            self._bus.health.count(f"jobs_{self._store.get(job.id).status}")
            self._arm.heartbeat(False)
            with self._lock:
                self._guards.pop(job.id, None)

    def _call(
        self, guard: JobGuard, topic: str, msg: Message, reply: type[R], timeout: float, what: str
    ) -> R:
        """A planner request in a helper thread, so cancel and presence are watched meanwhile."""
        future = self._calls.submit(self._bus.request, topic, msg, reply, timeout)

        def done() -> R | None:
            if not future.done():
                return None
            try:
                return future.result()
            except BusError as exc:
                raise JobAbortedError(f"{what} failed: {exc}") from None

        return guard.wait(done, timeout + 1.0, f"{what}: no answer within {timeout:.0f} s")

    def _execute(self, job: JobRow, guard: JobGuard) -> None:
        """Up to the request's `attempts` tries (`_attempt`); the last one's miss ends the job."""
        guard.check()  # every service it needs is on the bus, or abort at once
        tries = int(job.request["attempts"])
        tried: list[Grasp] = []
        for n in range(1, tries + 1):
            try:
                self._attempt(job, guard, tried, n, last=n == tries)
                return
            except GraspMissedError as miss:
                if n == tries:
                    raise
                log.info("job %s: try %d of %d missed (%s); trying again", job.id, n, tries, miss)

    def _missed(
        self, job_id: str, grasp: Grasp, miss: GraspMissedError, before: dict[str, float]
    ) -> None:
        """Record a missed try in the job: its grasp's rank, whether it was a pinch, stage,
        reason, and timings (the job's minus `before`, those at the try's start); the job has no
        chosen grasp again."""
        stored = self._store.get(job_id)
        timings = {k: round(v - before.get(k, 0.0), 4) for k, v in stored.timings.items()}
        stage = "verify" if miss.lifted else "grasp"
        missed = {"rank": grasp.rank, "pinch": grasp.descent > 0.0, "stage": stage,
                  "reason": str(miss), "timings": timings}  # fmt: skip
        self._change(job_id, attempts=[*stored.attempts, missed], grasp=None)

    def _attempt(
        self, job: JobRow, guard: JobGuard, tried: list[Grasp], n: int, last: bool
    ) -> None:
        """Try `n`: perceive, plan (grasps near those tried dropped), move, grasp, lift, verify,
        then place or hold. A miss (GraspMissedError) that is not the `last` try first brings
        the hand back: the object set down if lifted, the hand opened, backed off, returned; if
        the set-down pushed the arm too far off the plan to back off along it, the next try's
        motion plan starts where the arm stands.
        The arm's commands are named <job id>-<step>, from the second try <job id>-try<n>-<step>."""
        s = self._settings
        request, started = job.request, time.monotonic()
        tag = job.id if n == 1 else f"{job.id}-try{n}"
        before = dict(self._store.get(job.id).timings)

        # 1. perceive: a scene perception publishes after the try started (the first try: or
        # one captured up to scene_max_age before the request, the arm still since), made by
        # every sensor unless none is within complete_scene_wait (one sensor's is sparser)
        earliest = job.created - s.scene_max_age if n == 1 and s.scene_max_age > 0 else None

        def fresh() -> Scene | None:
            scene = self._scenes.newer_than(started) or self._recent_scene(earliest)
            if scene is None or not scene.sensors_missing:
                return scene
            return scene if time.monotonic() > started + s.complete_scene_wait else None

        with self._stage(guard, job.id, "perceive"):
            scene = guard.wait(
                fresh,
                s.scene_timeout,
                f"perception published no scene within {s.scene_timeout:.0f} s",
            )
            if scene.sensors_missing:
                log.warning("job %s plans on a scene without %s", job.id, scene.sensors_missing)

        # 2. plan: ranked grasps, then the planner tries them in order for an arm motion
        with self._stage(guard, job.id, "plan"):
            grasps = self._call(
                guard,
                keys.PLANNER_PLAN,
                PlanRequest(request_id=job.id, top_k=s.top_k, scene=scene, pinch=s.pinches),
                GraspList,
                s.plan_timeout,
                "grasp planning",
            )
            if not grasps.grasps:
                raise JobAbortedError(f"the planner found no grasp: {grasps.reason or 'none'}")
            candidates = untried(grasps.grasps, tried, s.retry_distance, s.retry_angle)
            if not candidates:
                raise JobAbortedError(
                    f"every grasp the planner found is one tried already ({len(tried)} missed)"
                )
            start = self._holding_arm(guard)
            start_hand = hand_shape(start.hand)
            motion = self._call(
                guard,
                keys.PLANNER_MOTION,
                MotionRequest(
                    request_id=job.id,
                    grasps=candidates,
                    start=start.positions,
                    start_hand=start_hand,
                    planner=request["planner"],
                    timeout=s.motion_planning_time,
                    lift_height=s.lift_height,
                ),
                MotionPlan,
                s.motion_timeout,
                "motion planning",
            )
            # each try's drops add up; those of a later try say which
            earlier = self._store.get(job.id).rejections if n > 1 else []
            marked = [r if n == 1 else f"try {n}: {r}" for r in motion.rejections]
            self._change(job.id, rejections=[*earlier, *marked])
            if motion.grasp is None:
                first = f" (first: {motion.rejections[0]})" if motion.rejections else ""
                raise JobAbortedError(
                    f"no reachable grasp among {len(candidates)}: {motion.reason or 'none'}{first}"
                )
            version = 2 if motion.grasp.descent > 0.0 else 1
            self._change(job.id, grasp=motion.grasp.to_json(version))
            approach, lift, place, retreat = split(motion.segments)
            approach, descent = descent_apart(approach)
        grasp = motion.grasp
        tried.append(grasp)
        self._arm.heartbeat(True)

        # 3. move: to the pre-grasp with the hand as it is, preshape it there, then bring the
        # palm to the grasp pose: a guarded move, since a hand that meets the object (or the
        # table) a little early and stops there, blocked, closes from where it stopped
        with self._stage(guard, job.id, "move"):
            cut = index_after(approach, "pre_grasp")
            self._moves(guard, tag, approach[:cut])
            fingers = np.full(3, grasp.preshape)
            self._hand(guard, tag, "preshape", spread=grasp.spread, fingers=fingers)
            self._moves(guard, tag, approach[cut:], blocked_ok=True)

        try:
            # 4. grasp: close until the fingers stall on the object (a pinch: while the palm
            # moves on, the fingertips sliding in along the table)
            with self._stage(guard, job.id, "grasp"):
                if descent:
                    self._close_descending(guard, tag, descent)
                else:
                    self._hand(guard, tag, "close")
                hand = self._arm.current(guard, since=time.monotonic()).hand
                if not verify.holds_object(hand, s.empty_hand_margin, s.lift_min_blocked):
                    raise GraspMissedError(_empty_hand(hand), lifted=False)

            # 5. lift
            with self._stage(guard, job.id, "lift"):
                # the closing hand may have pushed the wrist off the plan; the lift starts there.
                # A lift the load or a neighbour holds short of its goal goes on to verify,
                # which judges whether the object came up (a miss is then set down, tried again)
                self._moves(guard, tag, lift, blocked_ok=True, fade=True)

            # 6. verify: still held, a weight in the hand, and gone from where it stood
            with self._stage(guard, job.id, "verify"):
                self._verify(guard, tag, grasp, scene)
        except GraspMissedError as miss:
            if last:
                raise
            self._missed(job.id, grasp, miss, before)
            with self._stage(guard, job.id, "recover"):
                if miss.lifted:  # whatever the hand may still hold goes back down
                    self._moves(guard, tag, place, blocked_ok=True)
                try:
                    self._back_off(guard, tag, retreat, start_hand)
                except ArmOffPlanError as exc:  # the set-down pushed the arm off the plan
                    log.warning("%s: %s; the next try plans from where the arm stands", tag, exc)
            raise

        # 7. place (the default: set it down, open, retreat) or hold
        if request["after"] == "place":
            with self._stage(guard, job.id, "place"):
                # the object may meet the table before the plan's pose: set down there
                self._moves(guard, tag, place, blocked_ok=True)
                try:
                    self._back_off(guard, tag, retreat, start_hand)
                except ArmOffPlanError as exc:
                    raise JobAbortedError(
                        f"the object is set down and the hand open, but {exc}: the arm holds "
                        "there, and the next job plans from where it stands"
                    ) from None

    def _close_descending(self, guard: JobGuard, tag: str, descent: Segments) -> None:
        """Close the hand while the arm runs a pinch's descent (the driver runs the hand and the
        arm at once); a descent the table holds short is done. An error of either ends the job
        once both have ended."""
        with ThreadPoolExecutor(1, thread_name_prefix="close") as pool:  # leaving waits for it
            closing = pool.submit(self._hand, guard, tag, "close")
            self._moves(guard, tag, descent, blocked_ok=True)
            closing.result()

    def _back_off(
        self, guard: JobGuard, tag: str, retreat: Segments, start_hand: np.ndarray
    ) -> None:
        """Open the hand at the grasp, back off along the approach, give the hand back its start
        shape and return to the start (the transit was checked with the hand as it was then).
        A back-off that a contact holds a little short of its goal goes on: the return starts
        where the arm stopped, within `rebase_tolerance`, or the driver refuses it."""
        self._hand(guard, tag, "open")
        cut = index_after(retreat, "retreat")
        self._moves(guard, tag, retreat[:cut], blocked_ok=True, fade=True)
        spread, preshape = start_hand
        self._hand(guard, tag, "restore", spread=spread, fingers=np.full(3, preshape))
        self._moves(guard, tag, retreat[cut:])

    def _recent_scene(self, earliest: float | None) -> Scene | None:
        """The last scene if it was captured at or after wall time `earliest` (None: never)
        and after the arm last moved: the world as it still is, the arm where it still is."""
        scene = self._scenes.after(0)  # the last one, if any came
        if earliest is None or scene is None:
            return None
        return scene if earliest <= scene.stamp and self._arm.moved_at < scene.stamp else None

    def _holding_arm(self, guard: JobGuard) -> ArmState:
        """A fresh arm state in mode hold; a fault (a reset's jump, a brief overload) is given
        `arm_ready_timeout` to clear, an idle arm (it needs the pendant) none."""
        deadline = time.monotonic() + self._settings.arm_ready_timeout
        state = self._arm.current(guard)
        while state.mode not in ("hold", "idle") and time.monotonic() < deadline:
            time.sleep(POLL)
            state = self._arm.current(guard)
        if state.mode != "hold":
            raise JobAbortedError(_arm_not_ready(state.mode, state.faults))
        return state

    def _moves(
        self,
        guard: JobGuard,
        tag: str,
        segments: Segments,
        blocked_ok: bool = False,
        fade: bool = False,
    ) -> None:
        """Run the segments in turn, each from where the arm is (`start_where_the_arm_is`):
        contacts (closing fingers, an object set down) push the arm a little off the plan.
        With `fade`, an offset up to `lift_rebase_tolerance` is faded out over the segment, which
        starts once the pushed arm has come to rest: one sent while a joint still moves starts
        where the arm no longer is, and the driver refuses it. An offset larger than a segment
        can take raises ArmOffPlanError and sends nothing (the driver would refuse it)."""
        s = self._settings
        for seg in segments:
            q = self._settled_arm(guard) if fade else self._arm.current(guard).positions
            limit = s.lift_rebase_tolerance if fade else 0.0
            if reason := off_plan(seg, q, max(limit, s.rebase_tolerance)):
                raise ArmOffPlanError(reason)
            positions = start_where_the_arm_is(seg, q, s.rebase_tolerance, limit)
            self._arm.move(guard, f"{tag}-{seg.name}", seg.times, positions, seg.name, blocked_ok)

    def _settled_arm(self, guard: JobGuard) -> np.ndarray:
        """The arm's positions once every joint is slower than `settle_speed`, or as they are
        after `settle_timeout`."""
        s = self._settings
        deadline = time.monotonic() + s.settle_timeout
        while True:
            state = self._arm.current(guard, since=time.monotonic())
            if np.abs(state.velocities).max() <= s.settle_speed or time.monotonic() > deadline:
                return np.asarray(state.positions, dtype=float)

    def _hand(self, guard: JobGuard, tag: str, what: str, **kwargs: Any) -> None:
        action = "move" if what in ("preshape", "restore") else what
        command = HandCommand(id=f"{tag}-hand-{what}", action=action, **kwargs)
        self._arm.hand(guard, command, f"hand {what}")

    def _verify(self, guard: JobGuard, tag: str, grasp: Grasp, before: Scene) -> None:
        s = self._settings
        states = self._weighing(guard)
        hand, mass = states[-1].hand, verify.held_mass(states)
        if not verify.holds_object(hand, s.empty_hand_margin, s.lift_min_blocked):
            reason = "the object slipped out during the lift: " + _empty_hand(hand)
            raise GraspMissedError(reason, lifted=True)
        if np.isnan(mass):
            log.warning("%s verify: the arm cannot weigh the hand's load in this pose", tag)
        elif mass < s.verify_min_mass:
            raise GraspMissedError(
                f"the arm feels no weight in the lifted hand ({1000 * mass:.0f} g, at least "
                f"{1000 * s.verify_min_mass:.0f} g needed): the fingers stalled on something "
                "other than the object",
                lifted=True,
            )
        # the first scene to arrive may have been captured during the lift: take the second
        seen = self._scenes.count
        after = guard.wait(
            lambda: self._scenes.after(seen + 1),
            s.scene_timeout,
            f"perception published no scene within {s.scene_timeout:.0f} s after the lift",
        )
        center = verify.grasp_point(grasp)
        top = 0.5 * s.lift_height
        try:
            n0 = verify.table_points_near(before, center, s.verify_radius, top)
            n1 = verify.table_points_near(after, center, s.verify_radius, top)
        except ValueError as exc:
            raise JobAbortedError(f"cannot verify the lift: {exc}") from None
        log.info(
            "%s verify: %d fingers blocked (F1, F2, F3 at %s), %.0f g in the hand, "
            "%d -> %d points on the table",
            tag,
            verify.blocked_fingers(hand, s.empty_hand_margin),
            _degrees(hand[:3]),
            1000 * mass,
            n0,
            n1,
        )
        if n0 < s.verify_min_points:  # too few points to judge: the weight above decides
            if np.isnan(mass):
                raise JobAbortedError(
                    f"cannot verify the lift: only {n0} cloud points near the grasp before "
                    "lifting, and the arm cannot weigh the hand in this pose"
                )
            log.info("%s verify: too few points on the table to judge; the weight says held", tag)
            return
        if n1 > s.verify_keep_fraction * n0:
            raise GraspMissedError(
                f"the object still stands on the table after the lift ({n1} of {n0} points "
                "remain): the hand may hold only part of it or something else",
                lifted=True,
            )

    def _weighing(self, guard: JobGuard) -> list[ArmState]:
        """The arm's states over `weigh_time` once it has come to rest after the lift: what
        verify.held_mass averages (a state's torques alone carry the controller's ripple)."""
        self._settled_arm(guard)
        end = time.monotonic() + self._settings.weigh_time
        states = [self._arm.current(guard, since=time.monotonic())]
        while time.monotonic() < end:
            states.append(self._arm.current(guard, since=time.monotonic()))
        return states


def hand_shape(hand: np.ndarray) -> np.ndarray:
    """[spread, preshape] of an ArmState's hand ([F1, F2, F3, spread]): the most closed finger
    stands for all three, as the planner's hand model has one preshape; clipped to the ranges."""
    spread = float(np.clip(hand[3], *params.SPREAD_RANGE))
    preshape = float(np.clip(np.max(hand[:3]), *params.PRESHAPE_RANGE))
    return np.array([spread, preshape])


def _arm_not_ready(mode: str, faults: list[str]) -> str:
    detail = f" (faults: {', '.join(faults)})" if faults else ""
    if mode == "idle":
        return f"the arm is idle{detail}: activate it (Shift-Activate on the pendant) and retry"
    return f"the arm is {mode}{detail}, not holding: it cannot start a grasp"


def _degrees(angles: np.ndarray) -> str:
    return ", ".join(f"{np.degrees(a):.0f}°" for a in angles)


def _empty_hand(hand: np.ndarray) -> str:
    return f"the fingers closed on nothing (F1, F2, F3 at {_degrees(hand[:3])}); the arm holds"
