"""BarrettHand commands, one at a time on a worker thread, with progress, completion and cancel."""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.devices import Hand
from stair_grasp.arm_driver.errors import ArmDriverError
from stair_grasp.common.robot import params

log = logging.getLogger(__name__)

ACTIONS = ("init", "open", "close", "move", "stop")


@dataclass(frozen=True)
class HandRequest:
    id: str
    action: str
    spread: float | None = None
    fingers: np.ndarray | None = None


def check_request(request: HandRequest) -> None:
    """Refuse (ArmDriverError) an action the hand does not know or targets out of range."""
    if request.action not in ACTIONS:
        raise ArmDriverError(f"unknown hand action {request.action!r}")
    if request.action != "move":
        return
    if request.spread is None and request.fingers is None:
        raise ArmDriverError("move needs spread or fingers")
    if (
        request.spread is not None
        and not params.SPREAD_RANGE[0] <= request.spread <= params.SPREAD_RANGE[1]
    ):
        raise ArmDriverError(f"spread {request.spread:.3f} rad is outside {params.SPREAD_RANGE}")
    if request.fingers is not None:
        f = np.asarray(request.fingers, dtype=float)
        low, high = params.PROXIMAL_RANGE
        if f.shape != (3,) or not np.isfinite(f).all() or (f < low).any() or (f > high).any():
            raise ArmDriverError(f"fingers must be 3 angles in [{low:.2f}, {high:.2f}] rad")


class HandController:
    """Runs hand requests in order; `cancel` stops the one under way (the hand stops)."""

    def __init__(
        self, hand: Hand, on_update: Callable[[CommandUpdate], None], timeout: float = 10.0
    ):
        self.hand, self.on_update, self.timeout = hand, on_update, timeout
        self.initialized = False
        self._queue: queue.Queue[HandRequest | None] = queue.Queue()
        self._cancel = threading.Event()
        self._current: HandRequest | None = None
        self._thread = threading.Thread(target=self._run, name="hand", daemon=True)
        self._thread.start()

    def submit(self, request: HandRequest) -> None:
        check_request(request)
        if request.action == "stop":
            self.cancel("", "stop requested")
        self._queue.put(request)

    def cancel(self, command_id: str = "", reason: str = "canceled") -> bool:
        current = self._current
        if current is None or (command_id and current.id != command_id):
            return False
        self._cancel.set()
        return True

    def close(self) -> None:
        self._cancel.set()
        self._queue.put(None)
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while (request := self._queue.get()) is not None:
            self._current = request
            self._cancel.clear()
            try:
                self._execute(request)
            except ArmDriverError as exc:
                log.warning("hand %s failed: %s", request.action, exc)
                self.on_update(CommandUpdate(request.id, "aborted", reason=str(exc)))
            finally:
                self._current = None

    def _execute(self, request: HandRequest) -> None:
        self.on_update(CommandUpdate(request.id, "executing"))
        if request.action == "stop":
            self.hand.stop()
            self.on_update(CommandUpdate(request.id, "succeeded", 1.0))
            return
        if request.action == "init" or not self.initialized:
            self.hand.initialize(self.timeout)
            self.initialized = True
        if request.action == "open":
            self.hand.open()
        elif request.action == "close":
            self.hand.close()
        elif request.action == "move":
            self.hand.move(request.spread, request.fingers)
        if request.action != "init" and not self.hand.wait_done(self.timeout, self._cancel):
            self.hand.stop()
            canceled = self._cancel.is_set()
            state, reason = (
                ("canceled", "canceled") if canceled else ("aborted", "hand did not finish in time")
            )
            self.on_update(CommandUpdate(request.id, state, reason=reason))
            return
        self.on_update(CommandUpdate(request.id, "succeeded", 1.0))
