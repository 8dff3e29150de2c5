"""The job store: grasp jobs in SQLite, safe to use from several threads.

Jobs survive restarts. `recover()` runs at start-up: a job that was not finished when the
previous process stopped is marked aborted with that reason, never resumed.

WAL with synchronous=NORMAL: a commit is a write to the WAL, no fsync, and survives the
process dying (only an OS crash or power loss may lose the last commits). Checkpoints, which
do fsync, run on a thread of their own with its own connection, so a writer (the HTTP request
among them) does not wait for one, save once per WAL_FRAMES_LIMIT pages under heavy load.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from stair_grasp.api.errors import IdempotencyConflictError, JobNotFoundError

log = logging.getLogger(__name__)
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
    attempts TEXT NOT NULL DEFAULT '[]',
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs (created);
"""
_INSERT = (
    "INSERT INTO jobs (id, status, stage, reason, request, grasp, timings, rejections,"
    " idempotency_key, created, updated) VALUES (?, ?, ?, ?, ?, NULL, '{}', '[]', ?, ?, ?)"
    " ON CONFLICT (idempotency_key) DO NOTHING"
)
#: Columns added since the first release, with their definitions: added to an older file.
_ADDED_COLUMNS = {"attempts": "TEXT NOT NULL DEFAULT '[]'"}
CHECKPOINT_PERIOD = 0.5  # s between WAL checkpoints
WAL_FRAMES_LIMIT = 8192  # pages (32 MiB): a WAL this long is cut back, writers held meanwhile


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
    attempts: list[dict[str, Any]] = field(default_factory=list)  # earlier tries that missed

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
        attempts=json.loads(r["attempts"]),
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
        wal = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0] == "wal"
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        have = {r["name"] for r in self._db.execute("PRAGMA table_info(jobs)")}
        for column, definition in _ADDED_COLUMNS.items():
            if column not in have:
                self._db.execute(f"ALTER TABLE jobs ADD COLUMN {column} {definition}")
        self._closed = threading.Event()
        self._checkpointer: threading.Thread | None = None
        if wal:
            self._db.execute("PRAGMA wal_autocheckpoint=0")  # the checkpointer's job
            self._checkpointer = threading.Thread(
                target=self._checkpoints, args=(str(path),), name="jobs-checkpoint", daemon=True
            )
            self._checkpointer.start()

    def close(self) -> None:
        self._closed.set()
        if self._checkpointer is not None:
            self._checkpointer.join(timeout=5.0)
        with self._lock:
            self._db.close()  # the last connection: SQLite checkpoints the WAL and removes it

    def _checkpoints(self, path: str) -> None:
        """Copy the WAL into the database file every CHECKPOINT_PERIOD.

        PASSIVE: writers go on meanwhile, and the next one starts the WAL afresh when the copy
        caught up. Under a steady stream of writes it never does: past WAL_FRAMES_LIMIT the
        writers are held (the store's lock) for one TRUNCATE checkpoint of the last frames.
        """
        db = sqlite3.connect(path, isolation_level=None)
        try:
            while not self._closed.wait(CHECKPOINT_PERIOD):
                try:
                    _, frames, _ = db.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()
                    if frames > WAL_FRAMES_LIMIT:
                        with self._lock:
                            db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                except sqlite3.Error as exc:  # e.g. a disk error: the next period tries again
                    log.warning("WAL checkpoint of %s failed: %s", path, exc)
        finally:
            db.close()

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
        values = (job.id, job.status, job.stage, job.reason, json.dumps(request))
        with self._lock:
            # one statement for a new job; a key already used leaves the table as it was
            if self._db.execute(_INSERT, (*values, idempotency_key, now, now)).rowcount == 1:
                return job, True
            first = self._db.execute(
                "SELECT * FROM jobs WHERE idempotency_key = ?", (idempotency_key,)
            ).fetchone()
        row = _row(first)
        if row.request != request:
            raise IdempotencyConflictError(
                f"Idempotency-Key {idempotency_key!r} was first used with "
                f"a different request ({json.dumps(row.request)})"
            )
        return row, False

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
        """Write `job`'s mutable fields (status, stage, reason, grasp, timings, rejections,
        attempts)."""
        job = replace(job, updated=time.time())
        with self._lock:
            cur = self._db.execute(
                "UPDATE jobs SET status=?, stage=?, reason=?, grasp=?, timings=?, rejections=?,"
                " attempts=?, updated=? WHERE id=?",
                (
                    job.status,
                    job.stage,
                    job.reason,
                    None if job.grasp is None else json.dumps(job.grasp),
                    json.dumps(job.timings),
                    json.dumps(job.rejections),
                    json.dumps(job.attempts),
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
