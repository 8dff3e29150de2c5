"""The SQLite job store: round trips, idempotency, persistence, recovery, threads."""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from stair_grasp.api import store as store_module
from stair_grasp.api.errors import IdempotencyConflictError, JobNotFoundError
from stair_grasp.api.store import JobStore

BODY = {"after": "place", "planner": "prm", "scene": "latest"}


@pytest.fixture
def store(tmp_path: Path) -> JobStore:
    return JobStore(tmp_path / "jobs.sqlite3")


def test_create_get_update_round_trip(store: JobStore) -> None:
    job, new = store.create(BODY)
    assert new and job.status == "accepted" and job.stage == ""
    assert store.get(job.id) == job
    grasp = {"rank": 1, "score": 0.5}
    done = store.update(
        replace(
            job,
            status="executing",
            stage="plan",
            grasp=grasp,
            timings={"perceive": 0.1},
            rejections=["r1"],
            attempts=[{"rank": 1, "stage": "grasp", "reason": "missed", "timings": {}}],
        )
    )
    again = store.get(job.id)
    assert again == done
    assert (
        again.grasp == grasp and again.timings == {"perceive": 0.1} and again.rejections == ["r1"]
    )
    assert again.updated >= job.updated


def test_a_file_from_before_attempts_were_stored_gets_the_column(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite3"
    with sqlite3.connect(path) as db:  # the first release's table
        db.execute(
            "CREATE TABLE jobs (id TEXT PRIMARY KEY, status TEXT NOT NULL, stage TEXT NOT NULL,"
            " reason TEXT NOT NULL, request TEXT NOT NULL, grasp TEXT, timings TEXT NOT NULL,"
            " rejections TEXT NOT NULL, idempotency_key TEXT UNIQUE, created REAL NOT NULL,"
            " updated REAL NOT NULL)"
        )
        db.execute(
            "INSERT INTO jobs VALUES ('j1', 'succeeded', 'done', '', ?, NULL, '{}', '[]',"
            " NULL, 1.0, 2.0)",
            (json.dumps(BODY),),
        )
    db.close()
    store = JobStore(path)
    try:
        assert store.get("j1").attempts == []
        job, _ = store.create(BODY)
        store.update(replace(job, attempts=[{"rank": 2}]))
        assert store.get(job.id).attempts == [{"rank": 2}]
    finally:
        store.close()


def test_unknown_job_is_a_typed_error(store: JobStore) -> None:
    with pytest.raises(JobNotFoundError):
        store.get("nope")
    job, _ = store.create(BODY)
    with pytest.raises(JobNotFoundError):
        store.update(replace(job, id="other"))


def test_idempotency_key_returns_the_first_job(store: JobStore) -> None:
    first, new1 = store.create(BODY, "key-1")
    again, new2 = store.create(BODY, "key-1")
    assert new1 and not new2 and again.id == first.id
    with pytest.raises(IdempotencyConflictError, match="key-1"):
        store.create({**BODY, "after": "hold"}, "key-1")
    other, new3 = store.create(BODY, "key-2")
    assert new3 and other.id != first.id


def test_list_is_newest_first_with_limit_and_status(store: JobStore) -> None:
    ids = [store.create(BODY)[0].id for _ in range(5)]
    assert [j.id for j in store.recent()] == ids[::-1]
    assert [j.id for j in store.recent(limit=2)] == ids[:-3:-1]
    store.update(replace(store.get(ids[1]), status="aborted"))
    assert [j.id for j in store.recent(status="aborted")] == [ids[1]]


def test_jobs_survive_a_restart_and_unfinished_ones_are_aborted(tmp_path: Path) -> None:
    path = tmp_path / "jobs.sqlite3"
    first = JobStore(path)
    running, _ = first.create(BODY)
    first.update(replace(running, status="executing", stage="move"))
    queued, _ = first.create(BODY)
    done, _ = first.create(BODY)
    first.update(replace(done, status="succeeded", stage="done"))
    first.close()

    second = JobStore(path)
    recovered = {j.id: j for j in second.recover()}
    assert set(recovered) == {running.id, queued.id}
    r = second.get(running.id)
    assert r.status == "aborted" and "executing at stage move" in r.reason
    assert "not resumed" in r.reason
    assert second.get(queued.id).status == "aborted"
    assert second.get(done.id).status == "succeeded"
    assert second.recover() == []


def test_many_threads_create_and_read_safely(store: JobStore) -> None:
    ids: list[str] = []
    lock = threading.Lock()

    def work() -> None:
        for _ in range(10):
            job, _ = store.create(BODY)
            assert store.get(job.id).id == job.id
            with lock:
                ids.append(job.id)

    threads = [threading.Thread(target=work) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(ids)) == 80
    assert len(store.recent(limit=500)) == 80


def test_a_thread_of_its_own_checkpoints_the_wal_into_the_database_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(store_module, "CHECKPOINT_PERIOD", 0.02)
    path = tmp_path / "jobs.sqlite3"
    checkpointers = lambda: sum(t.name == "jobs-checkpoint" for t in threading.enumerate())  # noqa: E731
    before = checkpointers()
    jobs = JobStore(path)
    assert checkpointers() == before + 1
    assert jobs._db.execute("PRAGMA wal_autocheckpoint").fetchone()[0] == 0  # not by writers
    header_only = path.stat().st_size  # the tables are still in the WAL
    job, _ = jobs.create(BODY)
    deadline = time.monotonic() + 3.0
    while path.stat().st_size == header_only and time.monotonic() < deadline:
        time.sleep(0.01)
    assert path.stat().st_size > header_only
    jobs.close()
    assert checkpointers() == before
    assert JobStore(path).get(job.id) == job


def test_concurrent_retries_with_one_key_make_one_job(store: JobStore) -> None:
    results: list[tuple[str, bool]] = []
    lock = threading.Lock()

    def retry() -> None:
        job, new = store.create(BODY, "same-key")
        with lock:
            results.append((job.id, new))

    threads = [threading.Thread(target=retry) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({job_id for job_id, _ in results}) == 1
    assert sum(new for _, new in results) == 1
    assert len(store.recent(limit=500)) == 1
