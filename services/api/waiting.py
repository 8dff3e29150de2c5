"""Waiting inside a job: every wait also watches for cancel and for services leaving the bus."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from stair_grasp.api.errors import JobAbortedError, JobCanceledError
from stair_grasp.api.presence import Presence

T = TypeVar("T")
POLL = 0.02


@dataclass
class JobGuard:
    """A running job's cancel flag and the services it needs; `check()` raises if either fails."""

    presence: Presence
    needs: tuple[str, ...]
    cancel: threading.Event = field(default_factory=threading.Event)
    stage: str = ""

    def check(self) -> None:
        if self.cancel.is_set():
            raise JobCanceledError("canceled")
        missing = self.presence.missing(self.needs)
        if missing:
            during = f" during {self.stage}" if self.stage else ""
            raise JobAbortedError(
                f"no {', '.join(missing)} on the bus{during}: start it "
                "(`stair-grasp status` shows what runs) and submit the job again"
            )

    def wait(self, ready: Callable[[], T | None], timeout: float, why: str) -> T:
        """Poll `ready()` until it returns a value; JobAbortedError(`why`) after `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            self.check()
            value = ready()
            if value is not None:
                return value
            if time.monotonic() > deadline:
                raise JobAbortedError(why)
            time.sleep(POLL)


class Latest(Generic[T]):
    """The last message of a subscription, when it arrived (monotonic s) and how many came."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: T | None = None
        self._at = float("-inf")
        self.count = 0

    def put(self, value: T) -> None:
        with self._lock:
            self._value, self._at = value, time.monotonic()
            self.count += 1

    def after(self, n: int) -> T | None:
        """The last message once more than `n` have arrived in all, else None."""
        with self._lock:
            return self._value if self.count > n else None

    def newer_than(self, t: float) -> T | None:
        """The last message if it arrived after monotonic time `t`, else None."""
        with self._lock:
            return self._value if self._at > t else None
