"""Job change notifications, from the executive's thread to the HTTP server's event loop."""

from __future__ import annotations

import asyncio
import threading
from collections import defaultdict

from stair_grasp.api.store import JobRow


class JobEvents:
    """Fan-out of job changes to asyncio queues (one per SSE stream), thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._listeners: dict[str, set[tuple[asyncio.AbstractEventLoop, asyncio.Queue[JobRow]]]]
        self._listeners = defaultdict(set)

    def listen(self, job_id: str) -> asyncio.Queue[JobRow]:
        """A queue of the job's changes; call from the event loop; pair with `unlisten`."""
        q: asyncio.Queue[JobRow] = asyncio.Queue()
        with self._lock:
            self._listeners[job_id].add((asyncio.get_running_loop(), q))
        return q

    def unlisten(self, job_id: str, q: asyncio.Queue[JobRow]) -> None:
        with self._lock:
            listeners = self._listeners.get(job_id, set())
            listeners.difference_update({pair for pair in listeners if pair[1] is q})
            if not listeners:
                self._listeners.pop(job_id, None)

    def publish(self, job: JobRow) -> None:
        """Hand `job` to every listener of its id; callable from any thread."""
        with self._lock:
            listeners = list(self._listeners.get(job.id, ()))
        for loop, q in listeners:
            try:
                loop.call_soon_threadsafe(q.put_nowait, job)
            except RuntimeError:  # that loop has closed
                self.unlisten(job.id, q)
