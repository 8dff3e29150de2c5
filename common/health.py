"""Health counters every service keeps and publishes (bad messages, drops, its own events)."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

from stair_grasp.schemas import Health

log = logging.getLogger(__name__)


class HealthCounters:
    """Thread-safe counters, "missing input" flags, and the one-line-per-reason bad-input log."""

    def __init__(self, service: str) -> None:
        self.service = service
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()
        self._missing: dict[str, str] = {}
        self._logged: set[tuple[str, str]] = set()
        self.state = "starting"
        self.detail = ""

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counts[name] += n

    def bad_input(self, key: str, schema: str, reason: str) -> None:
        """Count a message that failed to decode; log it once per key and reason."""
        first_words = reason.split(":")[-1].strip()[:80]
        with self._lock:
            self._counts[f"bad_messages/{key}"] += 1
            new = (key, first_words) not in self._logged
            self._logged.add((key, first_words))
        if new:
            log.warning("skipping bad message on %s (schema %s): %s", key, schema, reason)

    def set_missing(self, name: str, why: str) -> None:
        with self._lock:
            self._missing[name] = why

    def clear_missing(self, name: str) -> None:
        with self._lock:
            self._missing.pop(name, None)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def snapshot(self) -> Health:
        with self._lock:
            missing = [f"{k}: {v}" for k, v in sorted(self._missing.items())]
            counters = dict(self._counts)
        state = self.state
        if state == "ok" and missing:
            state = "degraded"
        return Health(
            service=self.service,
            stamp=time.time(),
            state=state,
            counters=counters,
            missing=missing,
            detail=self.detail,
        )
