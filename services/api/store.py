"""The job store: grasp jobs in SQLite, safe to use from several threads.

Jobs survive restarts. `recover()` runs at start-up: a job that was not finished when the
previous process stopped is marked aborted with that reason, never resumed.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from stair_grasp.api.errors import IdempotencyConflictError, JobNotFoundError

TERMINAL = frozenset({"succeeded", "canceled", "aborted"})

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    stage TEXT NOT NULL,
    reason TEXT NOT NULL,
    request TEXT NOT NULL,
    grasp TEXT,
    timings TEXT NOT NULL,
    rejections TEXT NOT NULL,
    idempotency_key TEXT UNIQUE,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs (created);
"""


@dataclass(frozen=True)
class JobRow:
    """One stored job. `request` is the validated request body; `grasp` the chosen grasp's JSON."""

    id: str
    status: str
    stage: str
    request: dict[str, Any]
    created: float
    updated: float
    reason: str = ""
    grasp: dict[str, Any] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    rejections: list[str] = field(default_factory=list)
    idempotency_key: str | None = None

    @property
    def finished(self) -> bool:
        return self.status in TERMINAL


def _row(r: sqlite3.Row) -> JobRow:
    return JobRow(
        id=r["id"],
        status=r["status"],
        stage=r["stage"],
        reason=r["reason"],
        request=json.loads(r["request"]),
        grasp=json.loads(r["grasp"]) if r["grasp"] is not None else None,
        timings=json.loads(r["timings"]),
        rejections=json.loads(r["rejections"]),
        idempotency_key=r["idempotency_key"],
        created=r["created"],
        updated=r["updated"],
    )


class JobStore:
    """Grasp jobs in one SQLite file (WAL mode), one connection guarded by a lock."""

    def __init__(self, path: Path | str) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def create(
        self, request: dict[str, Any], idempotency_key: str | None = None
    ) -> tuple[JobRow, bool]:
        """Store a new accepted job; return it and True, or the key's first job and False."""
        now = time.time()
        job = JobRow(
            id=uuid.uuid4().hex,
            status="accepted",
            stage="",
            request=request,
            created=now,
            updated=now,
            idempotency_key=idempotency_key,
        )
        with self._lock:
            if idempotency_key is not None:
                first = self._db.execute(
                    "SELECT * FROM jobs WHERE idempotency_key = ?", (idempotency_key,)
                ).fetchone()
                if first is not None:
                    row = _row(first)
                    if row.request != request:
                        raise IdempotencyConflictError(
                            f"Idempotency-Key {idempotency_key!r} was first used with "
                            f"a different request ({json.dumps(row.request)})"
                        )
                    return row, False
            self._db.execute(
                "INSERT INTO jobs VALUES (?, ?, ?, ?, ?, NULL, '{}', '[]', ?, ?, ?)",
                (
                    job.id,
                    job.status,
                    job.stage,
                    job.reason,
                    json.dumps(request),
                    idempotency_key,
                    now,
                    now,
                ),
            )
        return job, True

    def get(self, job_id: str) -> JobRow:
        with self._lock:
            r = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if r is None:
            raise JobNotFoundError(f"no job {job_id!r}")
        return _row(r)

    def recent(self, limit: int = 50, status: str | None = None) -> list[JobRow]:
        """The newest `limit` jobs, newest first, optionally only those with `status`."""
        query, args = "SELECT * FROM jobs", []
        if status is not None:
            query, args = query + " WHERE status = ?", [status]
        with self._lock:
            rows = self._db.execute(
                query + " ORDER BY created DESC, rowid DESC LIMIT ?", (*args, limit)
            ).fetchall()
        return [_row(r) for r in rows]

    def update(self, job: JobRow) -> JobRow:
        """Write `job`'s mutable fields (status, stage, reason, grasp, timings, rejections)."""
        job = replace(job, updated=time.time())
        with self._lock:
            cur = self._db.execute(
                "UPDATE jobs SET status=?, stage=?, reason=?, grasp=?, timings=?, rejections=?,"
                " updated=? WHERE id=?",
                (
                    job.status,
                    job.stage,
                    job.reason,
                    None if job.grasp is None else json.dumps(job.grasp),
                    json.dumps(job.timings),
                    json.dumps(job.rejections),
                    job.updated,
                    job.id,
                ),
            )
        if cur.rowcount != 1:
            raise JobNotFoundError(f"no job {job.id!r}")
        return job

    def recover(self) -> list[JobRow]:
        """Mark every unfinished job aborted (the process that ran it is gone); return them."""
        with self._lock:
            rows = self._db.execute(
                "SELECT * FROM jobs WHERE status NOT IN ('succeeded', 'canceled', 'aborted')"
            ).fetchall()
        out = []
        for r in rows:
            job = _row(r)
            where = f" at stage {job.stage}" if job.stage else " before it started"
            reason = (
                f"the API service stopped while this job was {job.status}{where}; "
                "it was not resumed: check the arm, then submit a new job"
            )
            out.append(self.update(replace(job, status="aborted", reason=reason)))
        return out
