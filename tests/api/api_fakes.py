"""Test doubles of perception, the grasp planner and the arm driver, on a real Zenoh bus,
and a rig that runs the real executive against them.

They speak the real messages on the real keys, so the executive under test cannot tell them
from the services; their behaviour is set by plain attributes (see FakeCell).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
from helpers import free_port, wait_until

from stair_grasp.api.events import JobEvents
from stair_grasp.api.executive import NEEDS, Executive
from stair_grasp.api.models import GraspRequest
from stair_grasp.api.presence import Presence
from stair_grasp.api.settings import ExecutiveSettings
from stair_grasp.api.store import JobRow, JobStore
from stair_grasp.api.verify import GRASP_DEPTH
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.robot import model, params
from stair_grasp.deploy.router import router_in_thread
from stair_grasp.schemas import (
    ArmState,
    CameraView,
    Cancel,
    CommandStatus,
    Grasp,
    GraspJob,
    GraspList,
    HandCommand,
    Heartbeat,
    JointTrajectory,
    MotionPlan,
    MotionRequest,
    PlanRequest,
    Pose,
    Scene,
    TrajectorySegment,
    keys,
)

CLOSED = float(params.PROXIMAL_RANGE[1])
SEGMENTS = ("pre_grasp", "approach", "lift", "place", "retreat", "return")
#: A pinch's: the descent while the hand closes, and its reverse.
PINCH_SEGMENTS = ("pre_grasp", "approach", "descent", "lift", "place", "ascent", "retreat",
                  "return")  # fmt: skip
STEP = np.array([0.02, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0])  # rad, each segment's motion


#: The fake arm's pose: reaching over the table, where the torques weigh what the hand holds.
REACHING = np.array([0.0, 1.2, 0.0, 1.5, 0.0, 0.4, 0.0])


def the_grasp(rank: int = 1, descent: float = 0.0) -> Grasp:
    """The planner double's grasp of `rank`; each next one 3 cm further along y."""
    y = 0.03 * (rank - 1)
    pose = Pose(position=np.array([0.6, y, 0.12]), quaternion=np.array([1.0, 0.0, 0.0, 0.0]))
    return Grasp(
        rank=rank, score=1.0 - 0.1 * rank, palm_pose=pose, spread=0.0, preshape=0.6,
        joints=np.zeros(7), descent=descent,
    )  # fmt: skip


def object_cloud() -> np.ndarray:
    """A table (z = 0) and a box under the grasp, whose grasp point is (0.6, 0, 0.07)."""
    rng = np.random.default_rng(1)
    table = np.c_[rng.uniform(0.3, 0.9, (500, 2)), np.zeros(500)]
    box = rng.uniform([0.58, -0.02, 0.0], [0.62, 0.02, 0.08], (300, 3))
    cloud: np.ndarray = np.r_[table, box].astype(np.float32)
    return cloud


class FakeCell:
    """What the executive talks to. Set attributes (see reset) to choose each fake's answer."""

    def __init__(self, config: BusConfig, driver: bool = True) -> None:
        """With `driver` False, a real arm driver answers; the lift is then seen on arm/status."""
        self.config = config
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.reset()
        self.perception = Bus("perception", self.config)
        self.planner = Bus("grasp_planner", self.config)
        self._scene_pub = self.perception.publisher(keys.PERCEPTION_SCENE, Scene, large=True)
        self.planner.serve(keys.PLANNER_PLAN, PlanRequest, self._plan)
        self.planner.serve(keys.PLANNER_MOTION, MotionRequest, self._motion)
        loops = [(self._publish_scene, 0.05)]
        self.buses = [self.perception, self.planner]
        if driver:
            self.driver = Bus("arm_driver", self.config)
            self.buses.append(self.driver)
            self._state_pub = self.driver.publisher(keys.ARM_STATE, ArmState)
            self._status_pub = self.driver.publisher(keys.ARM_STATUS, CommandStatus)
            self.driver.serve(keys.ARM_TRAJECTORY, JointTrajectory, self._trajectory)
            self.driver.serve(keys.ARM_HAND, HandCommand, self._hand)
            self.driver.subscribe(keys.ARM_CANCEL, Cancel, self._cancel)
            self.driver.subscribe(
                keys.EXECUTIVE_HEARTBEAT,
                Heartbeat,
                lambda _m: self.beats.append(time.monotonic()),
                queue_size=256,
            )
            loops.append((self._publish_state, 0.02))
        else:
            self.perception.subscribe(keys.ARM_STATUS, CommandStatus, self._seen, queue_size=64)
        self._threads = [
            threading.Thread(target=self._loop, args=(f, p), daemon=True) for f, p in loops
        ]
        for t in self._threads:
            t.start()

    def reset(self) -> None:
        """Back to the default behaviour and an empty record (between tests)."""
        self.segment_time: dict[str, float] = {}  # seconds per segment, default 0.05
        self.no_grasps = False  # the planner finds none
        self.grasps_per_plan = 1  # the planner's answer: the_grasp(1), the_grasp(2), ...
        self.descent = 0.0  # the planner's grasps' descent (> 0: pinches)
        self.pinches_asked: bool | None = None  # PlanRequest.pinch of the last plan
        self.close_time = 0.02  # seconds the hand takes to close
        self.arrivals: dict[str, float] = {}  # monotonic arrival of each command, by its name
        self.unreachable = False  # the motion planner rejects every grasp
        self.abort_segment = ""  # the driver aborts this segment (a lost CAN link)
        self.abort_reason = "lost CAN link: no position replies from pucks 1-7"
        self.trajectories: dict[str, np.ndarray] = {}  # positions sent, by segment name
        self.closed_fingers = (1.2, 1.25, 1.1)  # where the fingers stall on the object
        self.empty_closes = 0  # this many closes first close on nothing
        self.object_lifts = True  # the object leaves the table when the lift ends
        self.object_mass = 0.2  # kg the arm's torques show in the hand once it has lifted
        self.object_points = 300  # of the box under the grasp, in each scene (at most 300)
        self.other_load = 0.0  # kg more, in the closed hand, as if it held something else
        self.publish_scenes = True
        self.sensors_missing: list[str] = []  # in each scene perception publishes
        self.cameras: list[CameraView] = []  # the camera views of each scene
        self.commands: list[str] = []  # command ids, in the order received
        self.cancels: list[Cancel] = []
        self.beats: list[float] = []  # heartbeat arrival times
        self.statuses: list[CommandStatus] = []  # arm/status seen (with a real driver)
        self.hand = np.array([0.1, 0.2, 0.15, 0.0])  # [F1, F2, F3, spread]
        self.mode = "hold"  # the arm's mode in its state
        self.mode_until = 0.0  # monotonic time until which the mode is `mode`, then hold
        self.positions = REACHING.copy()  # the arm's joints, as the driver reports them
        self.ends_at: dict[str, np.ndarray] = {}  # where a segment leaves the arm, not its end
        self.velocities = np.zeros(7)
        self.start = np.zeros(7)  # the arm's start in the last MotionRequest
        self.start_hand: np.ndarray | None = None  # its start_hand
        self.hand_moves: list[tuple[str, float | None, np.ndarray | None]] = []
        self.on_table = True
        self._canceled: set[str] = set()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()
        for bus in self.buses:
            bus.close()

    def kill(self, service: str) -> None:
        """Take one fake off the bus (its liveliness token goes)."""
        bus = {"perception": self.perception, "grasp_planner": self.planner}[service]
        if service == "perception":
            self.publish_scenes = False
        bus.close()

    # --- perception ------------------------------------------------------------------------

    def _loop(self, fn, period: float) -> None:  # type: ignore[no-untyped-def]
        while not self._stop.wait(period):
            fn()

    def _seen(self, status: CommandStatus) -> None:
        """Record the real driver's statuses; once it finishes the lift, the object is gone."""
        self.statuses.append(status)
        if status.id.endswith("-lift") and status.state == "succeeded" and self.object_lifts:
            self.on_table = False

    def _publish_scene(self) -> None:
        if not self.publish_scenes:
            return
        cloud = object_cloud()[: 500 + self.object_points]
        if not self.on_table:
            cloud = cloud[:500]
        self._scene_pub.put(
            Scene(
                stamp=time.time(),
                seq=0,
                points=cloud,
                table_plane=np.array([0.0, 0.0, 1.0, 0.0]),
                sensors_missing=list(self.sensors_missing),
                cameras=list(self.cameras),
            )
        )

    # --- planner ---------------------------------------------------------------------------

    def _plan(self, req: PlanRequest) -> GraspList:
        if self.no_grasps:
            return GraspList(request_id=req.request_id, stamp=time.time(), reason="no candidates")
        self.pinches_asked = req.pinch
        grasps = [the_grasp(k, self.descent) for k in range(1, self.grasps_per_plan + 1)]
        return GraspList(request_id=req.request_id, stamp=time.time(), grasps=grasps)

    def _motion(self, req: MotionRequest) -> MotionPlan:
        rejections = ["grasp 2: collides with the table"]
        if self.unreachable:
            return MotionPlan(
                request_id=req.request_id, rejections=rejections, reason="no IK for any grasp"
            )
        self.start = np.asarray(req.start, dtype=float)
        self.start_hand = req.start_hand
        segments, q = [], self.start
        names = PINCH_SEGMENTS if req.grasps[0].descent > 0.0 else SEGMENTS
        for name, sign in zip(names, (1,) * (len(names) // 2) + (-1,) * (len(names) // 2),
                              strict=True):  # fmt: skip
            end = q + sign * STEP  # small chained motions out and back
            times = np.array([0.0, self.segment_time.get(name, 0.05)])
            segments.append(TrajectorySegment(name=name, times=times, positions=np.stack([q, end])))
            q = end
        return MotionPlan(
            request_id=req.request_id, grasp=req.grasps[0], segments=segments, rejections=rejections
        )

    # --- driver ----------------------------------------------------------------------------

    def _publish_state(self) -> None:
        closed = bool(self.hand[:3].any())
        held = (0.0 if self.on_table else self.object_mass) + self.other_load if closed else 0.0
        self._state_pub.put(
            ArmState(
                stamp=time.time(),
                seq=0,
                positions=self.positions.copy(),
                velocities=self.velocities.copy(),
                torques=model.holding_torques(self.positions, self.hand, held, GRASP_DEPTH),
                hand=self.hand.copy(),
                mode=self.mode if time.monotonic() < self.mode_until else "hold",
            )
        )

    def _status(self, cid: str, state: str, reason: str = "") -> CommandStatus:
        return CommandStatus(id=cid, stamp=time.time(), state=state, reason=reason)

    def _run(
        self,
        cid: str,
        duration: float,
        then: str = "",
        reason: str = "",
        end: np.ndarray | None = None,
    ) -> None:
        """Run a command for `duration` s; a trajectory that succeeds leaves the arm at `end`."""

        def go() -> None:
            self._status_pub.put(self._status(cid, "executing"))
            deadline = time.monotonic() + duration
            while time.monotonic() < deadline:
                with self._lock:
                    if cid in self._canceled or "" in self._canceled:
                        self._status_pub.put(self._status(cid, "canceled", "canceled"))
                        return
                time.sleep(0.005)
            if then == "lifted" and self.object_lifts:
                self.on_table = False
            if then == "closed":
                empty = self.empty_closes > 0
                self.empty_closes -= empty
                self.hand[:3] = (CLOSED,) * 3 if empty else self.closed_fingers
            if then == "opened":
                self.hand[:3] = 0.0
            if end is not None and not reason:
                self.positions = end.copy()
            state = "aborted" if reason else "succeeded"
            self._status_pub.put(self._status(cid, state, reason))

        threading.Thread(target=go, daemon=True).start()

    def _trajectory(self, msg: JointTrajectory) -> CommandStatus:
        self.commands.append(msg.id)
        name = msg.id.rsplit("-", 1)[-1]
        self.arrivals[name] = time.monotonic()
        self.trajectories[name] = np.asarray(msg.positions, dtype=float)
        reason = self.abort_reason if name == self.abort_segment else ""
        then = "lifted" if name == "lift" else ""
        end = self.ends_at.get(name, self.trajectories[name][-1])
        self._run(msg.id, float(msg.times[-1]), then, reason, end)
        return self._status(msg.id, "accepted")

    def _hand(self, msg: HandCommand) -> CommandStatus:
        self.commands.append(msg.id)
        if msg.action == "move":
            self.hand_moves.append((msg.id.rsplit("-", 1)[-1], msg.spread, msg.fingers))
        then = {"close": "closed", "open": "opened"}.get(msg.action, "")
        self.arrivals[f"hand-{msg.action}"] = time.monotonic()
        self._run(msg.id, self.close_time if msg.action == "close" else 0.02, then)
        return self._status(msg.id, "accepted")

    def _cancel(self, msg: Cancel) -> None:
        with self._lock:
            self._canceled.add(msg.id)
        self.cancels.append(msg)


@dataclass
class Rig:
    """A router, the doubles, and a real executive with its store, presence and bus."""

    cell: FakeCell
    store: JobStore
    executive: Executive
    presence: Presence
    published: list[GraspJob]
    bus: Bus

    def submit(self, after: str = "place", attempts: int = 1) -> str:
        job, _ = self.store.create(GraspRequest(after=after, attempts=attempts).model_dump())
        self.executive.submit(job)
        return job.id

    def finish(self, job_id: str, timeout: float = 8.0) -> JobRow:
        assert wait_until(lambda: self.store.get(job_id).finished, timeout), self.store.get(job_id)
        return self.store.get(job_id)


SETTINGS = ExecutiveSettings(
    scene_timeout=1.0,
    complete_scene_wait=0.3,
    command_margin=1.0,
    hand_timeout=1.0,
    plan_timeout=2.0,
    motion_timeout=2.0,
    arm_ready_timeout=1.0,
    rebase_tolerance=0.03,
    scene_max_age=0.0,  # each try waits for a new scene (test_api_recent_scene.py: a recent one)
)


@contextmanager
def running_rig(data_dir: Path, settings: ExecutiveSettings = SETTINGS) -> Iterator[Rig]:
    with router_in_thread() as config:
        yield from _rig(config, data_dir, settings)


def _rig(
    config: BusConfig, data_dir: Path, settings: ExecutiveSettings = SETTINGS
) -> Iterator[Rig]:
    cell = FakeCell(config)
    bus = Bus("api", config)
    published: list[GraspJob] = []
    bus.subscribe(keys.EXECUTIVE_JOB, GraspJob, published.append, queue_size=256)
    store = JobStore(data_dir / "jobs.sqlite3")
    presence = Presence(bus, period=0.05, watched=NEEDS)
    executive = Executive(bus, store, JobEvents(), presence, settings)
    executive.start()
    try:
        assert wait_until(lambda: not presence.missing(NEEDS), 3)
        yield Rig(cell, store, executive, presence, published, bus)
    finally:
        executive.close()
        presence.close()
        cell.close()
        bus.close()
        store.close()


class Server:
    def __init__(self, config: BusConfig, data_dir: Path, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.data_dir = data_dir
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "stair_grasp.api",
                "--port",
                str(self.port),
                "--data-dir",
                str(data_dir),
            ],
            env={**os.environ, **config.env(), **env},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        assert wait_until(self._up, 15), "the API did not start"

    def _up(self) -> bool:
        try:
            return httpx.get(f"{self.url}/livez", timeout=0.5).status_code == 200
        except httpx.HTTPError:
            return False

    @property
    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {(self.data_dir / 'token').read_text().strip()}"}

    def stop(self, sig: int = signal.SIGTERM) -> int:
        self.proc.send_signal(sig)
        return self.proc.wait(timeout=10)
