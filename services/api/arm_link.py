"""The executive's side of the arm driver: state, trajectories, hand commands, cancel, heartbeat.

Every command is sent once (a request answered accepted or refused); its progress and end come
on arm/status. A command that ends badly, or is not finished in time, aborts the job with the
driver's reason; a cancel stops the arm (arm/cancel) and waits for the driver to confirm it.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

import numpy as np

from stair_grasp.api.errors import JobAbortedError, JobCanceledError
from stair_grasp.api.settings import ExecutiveSettings
from stair_grasp.api.waiting import POLL, JobGuard, Latest
from stair_grasp.common.bus import Bus, BusError
from stair_grasp.schemas import (
    ArmState,
    Cancel,
    CommandStatus,
    HandCommand,
    Heartbeat,
    JointTrajectory,
    Message,
    keys,
)

log = logging.getLogger(__name__)

FINISHED = frozenset({"succeeded", "aborted", "canceled"})
CANCEL_WAIT = 2.0
#: How the arm driver's reason for a motion it ended blocked short of its goal begins
#: (stair_grasp.arm_driver.control.NOT_REACHED; a test keeps the two the same).
BLOCKED = "did not reach the goal"


class ArmLink:
    """Commands the arm through the bus on behalf of one job at a time."""

    def __init__(self, bus: Bus, settings: ExecutiveSettings) -> None:
        self._bus = bus
        self._settings = settings
        self.state: Latest[ArmState] = Latest()
        #: The stamp (wall clock) of the last state in which the arm moved faster than
        #: `settle_speed` or did not hold (of the first state, before any such).
        self.moved_at = float("inf")
        self._waiting: dict[str, queue.Queue[CommandStatus]] = {}
        self._lock = threading.Lock()
        self._cancel = bus.publisher(keys.ARM_CANCEL, Cancel)
        self._beat = bus.publisher(keys.EXECUTIVE_HEARTBEAT, Heartbeat)
        bus.subscribe(keys.ARM_STATE, ArmState, self._on_state, latest=True)
        bus.subscribe(keys.ARM_STATUS, CommandStatus, self._on_status, queue_size=64)
        self._beating = threading.Event()
        self._stop = threading.Event()
        self._beats = threading.Thread(target=self._heartbeat, name="heartbeat", daemon=True)
        self._beats.start()

    # --- state -----------------------------------------------------------------------------

    def _on_state(self, state: ArmState) -> None:
        moving = np.abs(state.velocities).max() > self._settings.settle_speed
        if moving or state.mode != "hold" or self.moved_at == float("inf"):
            self.moved_at = state.stamp
        self.state.put(state)

    def current(self, guard: JobGuard, since: float | None = None) -> ArmState:
        """A fresh ArmState (arrived after monotonic `since`, if given), else the job aborts."""
        age = self._settings.state_max_age
        return guard.wait(
            lambda: self.state.newer_than(max(time.monotonic() - age, since or -1e300)),
            timeout=1.0,
            why=f"no arm state from arm_driver for {age:.1f} s: is it connected to the arm?",
        )

    # --- commands --------------------------------------------------------------------------

    def move(
        self,
        guard: JobGuard,
        command_id: str,
        times: np.ndarray,
        positions: np.ndarray,
        what: str,
        blocked_ok: bool = False,
    ) -> None:
        """Run one joint trajectory to its end; with `blocked_ok` (setting an object down), one
        the driver ends blocked short of its goal counts as done."""
        msg = JointTrajectory(id=command_id, times=times, positions=positions)
        limit = float(times[-1]) + self._settings.command_margin
        self._command(guard, keys.ARM_TRAJECTORY, msg, command_id, limit, what, blocked_ok)

    def hand(self, guard: JobGuard, command: HandCommand, what: str) -> None:
        """Run one hand command to its end (`close` ends when the fingers stall)."""
        self._command(
            guard, keys.ARM_HAND, command, command.id, self._settings.hand_timeout, what, False
        )

    def stop(self, reason: str) -> None:
        """Stop whatever the arm and hand run and hold (never raises)."""
        try:
            self._cancel.put(Cancel(id="", reason=reason))
        except Exception:
            log.exception("could not send arm/cancel")

    def heartbeat(self, on: bool) -> None:
        """Start or stop the executive's heartbeat (the driver holds the arm when it stops)."""
        if on:
            self._beating.set()
        else:
            self._beating.clear()

    def close(self) -> None:
        self._stop.set()
        self._beats.join(timeout=1.0)

    # --- internals -------------------------------------------------------------------------

    def _command(
        self,
        guard: JobGuard,
        topic: str,
        msg: Message,
        command_id: str,
        limit: float,
        what: str,
        blocked_ok: bool,
    ) -> None:
        statuses: queue.Queue[CommandStatus] = queue.Queue()
        with self._lock:
            self._waiting[command_id] = statuses
        try:
            guard.check()
            try:
                reply = self._bus.request(topic, msg, CommandStatus, self._settings.command_timeout)
            except BusError as exc:
                raise JobAbortedError(f"arm_driver did not take the {what}: {exc}") from None
            if reply.state == "refused":
                raise JobAbortedError(f"arm_driver refused the {what}: {reply.reason}")
            if reply.reason:  # e.g. a trajectory slowed to stay within the limits
                log.info("arm_driver took the %s: %s", what, reply.reason)
            self._follow(guard, statuses, command_id, limit, what, blocked_ok)
        finally:
            with self._lock:
                self._waiting.pop(command_id, None)

    def _follow(
        self,
        guard: JobGuard,
        statuses: queue.Queue[CommandStatus],
        command_id: str,
        limit: float,
        what: str,
        blocked_ok: bool,
    ) -> None:
        deadline = time.monotonic() + limit
        while True:
            try:
                guard.check()
            except JobCanceledError:
                self._cancel_and_wait(statuses, command_id)
                raise
            except JobAbortedError:
                self.stop(f"job stopped during the {what}")
                raise
            try:
                status = statuses.get(timeout=POLL)
            except queue.Empty:
                if time.monotonic() > deadline:
                    self.stop(f"{what} overran")
                    raise JobAbortedError(
                        f"the {what} did not finish in time (no progress from arm_driver); "
                        "the arm was told to hold"
                    ) from None
                continue
            # progress keeps it alive: a trajectory the driver had to slow down takes longer
            deadline = max(deadline, time.monotonic() + self._settings.command_margin)
            if status.state == "succeeded":
                return
            if blocked_ok and status.state == "aborted" and status.reason.startswith(BLOCKED):
                log.info("the %s stopped short, blocked: %s", what, status.reason)
                return
            if status.state in FINISHED:
                raise JobAbortedError(f"the arm driver {status.state} the {what}: {status.reason}")

    def _cancel_and_wait(self, statuses: queue.Queue[CommandStatus], command_id: str) -> None:
        self._cancel.put(Cancel(id=command_id, reason="job canceled"))
        deadline = time.monotonic() + CANCEL_WAIT
        while time.monotonic() < deadline:
            try:
                if statuses.get(timeout=POLL).state in FINISHED:
                    return
            except queue.Empty:
                continue
        log.warning("arm_driver did not confirm the cancel of %s; stopping everything", command_id)
        self.stop("job canceled")

    def _on_status(self, status: CommandStatus) -> None:
        with self._lock:
            target = self._waiting.get(status.id)
        if target is not None:
            target.put(status)

    def _heartbeat(self) -> None:
        period = 1.0 / self._settings.heartbeat_rate
        seq = 0
        while not self._stop.is_set():
            if self._beating.wait(timeout=0.1):
                seq += 1
                self._beat.put(Heartbeat(stamp=time.time(), seq=seq, source="api"))
                self._stop.wait(period)
