"""Which services are on the bus: a cached view of the liveliness tokens, polled in a thread."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterable

from stair_grasp.common.bus import Bus

log = logging.getLogger(__name__)


class Presence:
    """Polls `bus.alive()` every `period` seconds; `alive` is the last answer.

    Each of `watched` that is not on the bus is marked missing in the bus's health.
    """

    def __init__(self, bus: Bus, period: float = 0.2, watched: Iterable[str] = ()) -> None:
        self._bus = bus
        self._period = period
        self._watched = tuple(watched)
        self._alive: frozenset[str] = frozenset()
        self._fresh = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="presence", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> frozenset[str]:
        self._fresh.wait(timeout=2.0)  # the first answer, once
        return self._alive

    def missing(self, services: Iterable[str]) -> list[str]:
        """Those of `services` whose tokens are not on the bus, sorted."""
        alive = self.alive
        return sorted(s for s in services if s not in alive)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._alive = frozenset(self._bus.alive(timeout=0.5))
                self._fresh.set()
                for name in self._watched:
                    if name in self._alive:
                        self._bus.health.clear_missing(name)
                    else:
                        self._bus.health.set_missing(name, "not on the bus")
            except Exception:  # a closing session: stop quietly
                log.debug("liveliness query failed", exc_info=True)
            self._stop.wait(self._period)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
