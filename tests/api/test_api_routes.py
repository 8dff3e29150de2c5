"""The HTTP routes over a real store, with the executive and the bus view replaced by fakes."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from stair_grasp.api.app import build_app
from stair_grasp.api.deps import ApiParts
from stair_grasp.api.errors import JobStateError
from stair_grasp.api.events import JobEvents
from stair_grasp.api.store import JobRow, JobStore

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@dataclass
class FakeRunner:
    store: JobStore
    submitted: list[str] = field(default_factory=list)

    def submit(self, job: JobRow) -> None:
        self.submitted.append(job.id)

    def cancel(self, job_id: str) -> JobRow:
        job = self.store.get(job_id)
        if job.finished:
            raise JobStateError(f"job {job_id} already {job.status}")
        return self.store.update(replace(job, status="canceled", reason="canceled"))


@dataclass
class FakePresence:
    alive: frozenset[str] = frozenset({"api"})

    def missing(self, services: Iterable[str]) -> list[str]:
        return sorted(s for s in services if s not in self.alive)


@dataclass
class Api:
    client: TestClient
    store: JobStore
    runner: FakeRunner
    presence: FakePresence
    events: JobEvents


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    store = JobStore(tmp_path / "jobs.sqlite3")
    runner, presence, events = FakeRunner(store), FakePresence(), JobEvents()
    parts = ApiParts(store, runner, events, presence, TOKEN, ("perception", "arm_driver"))
    with TestClient(build_app(parts)) as client:
        yield Api(client, store, runner, presence, events)


def test_post_grasp_needs_the_bearer_token(api: Api) -> None:
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
        r = api.client.post("/grasp", headers=headers)
        assert r.status_code == 401
        assert r.headers["www-authenticate"] == "Bearer"
    assert api.runner.submitted == []


def test_post_grasp_accepts_and_locates_the_job(api: Api) -> None:
    r = api.client.post("/grasp", headers=AUTH)
    assert r.status_code == 202
    job = r.json()
    assert r.headers["location"] == f"/grasp/{job['id']}"
    assert job["status"] == "accepted" and job["stage"] is None
    assert job["request"] == {"after": "place", "planner": "prm", "scene": "latest", "attempts": 3}
    assert api.runner.submitted == [job["id"]]
    got = api.client.get(r.headers["location"])
    assert got.status_code == 200 and got.json()["id"] == job["id"]


def test_post_grasp_body_choices_and_bad_bodies(api: Api) -> None:
    r = api.client.post("/grasp", headers=AUTH, json={"after": "hold", "planner": "rrtconnect"})
    assert r.status_code == 202
    assert r.json()["request"]["after"] == "hold"
    assert r.json()["request"]["planner"] == "rrtconnect"
    wrong = ({"after": "drop"}, {"planner": "astar"}, {"scene": "old"}, {"attempts": 0})
    for bad in (*wrong, {"attempts": 9}, {"extra": 1}, [1]):
        r = api.client.post("/grasp", headers=AUTH, json=bad)
        assert r.status_code == 422, bad
        assert r.json()["detail"]
    r = api.client.post(
        "/grasp", headers={**AUTH, "Content-Type": "application/json"}, content=b"{not json"
    )
    assert r.status_code in (400, 422)
    assert len(api.runner.submitted) == 1


def test_idempotency_key_returns_the_first_job_and_grasps_once(api: Api) -> None:
    headers = {**AUTH, "Idempotency-Key": "retry-1"}
    first = api.client.post("/grasp", headers=headers, json={"after": "hold"})
    again = api.client.post("/grasp", headers=headers, json={"after": "hold"})
    assert first.status_code == again.status_code == 202
    assert first.json()["id"] == again.json()["id"]
    assert again.headers["location"] == first.headers["location"]
    assert api.runner.submitted == [first.json()["id"]]
    clash = api.client.post("/grasp", headers=headers, json={"after": "place"})
    assert clash.status_code == 409 and "retry-1" in clash.json()["detail"]


def test_list_and_filter(api: Api) -> None:
    ids = [api.client.post("/grasp", headers=AUTH).json()["id"] for _ in range(3)]
    listed = api.client.get("/grasp").json()["jobs"]
    assert [j["id"] for j in listed] == ids[::-1]
    assert len(api.client.get("/grasp?limit=1").json()["jobs"]) == 1
    assert api.client.get("/grasp?limit=0").status_code == 422
    assert api.client.get("/grasp?status=bogus").status_code == 422
    api.store.update(replace(api.store.get(ids[0]), status="aborted", reason="x"))
    aborted = api.client.get("/grasp?status=aborted").json()["jobs"]
    assert [j["id"] for j in aborted] == [ids[0]]


def test_unknown_job_is_404(api: Api) -> None:
    assert api.client.get("/grasp/nope").status_code == 404
    assert api.client.post("/grasp/nope/cancel", headers=AUTH).status_code == 404
    assert api.client.get("/grasp/nope/events").status_code == 404


def test_cancel(api: Api) -> None:
    job_id = api.client.post("/grasp", headers=AUTH).json()["id"]
    assert api.client.post(f"/grasp/{job_id}/cancel").status_code == 401
    r = api.client.post(f"/grasp/{job_id}/cancel", headers=AUTH)
    assert r.status_code == 200 and r.json()["status"] == "canceled"
    again = api.client.post(f"/grasp/{job_id}/cancel", headers=AUTH)
    assert again.status_code == 409 and "already canceled" in again.json()["detail"]


def _events(text: str) -> list[dict[str, Any]]:
    return [
        json.loads(line.removeprefix("data: "))
        for line in text.splitlines()
        if line.startswith("data: ")
    ]


def test_events_of_a_finished_job_end_at_once(api: Api) -> None:
    job_id = api.client.post("/grasp", headers=AUTH).json()["id"]
    api.store.update(replace(api.store.get(job_id), status="aborted", reason="no planner"))
    r = api.client.get(f"/grasp/{job_id}/events")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
    assert "event: job" in r.text
    assert [e["status"] for e in _events(r.text)] == ["aborted"]


def test_events_stream_every_change_until_the_end(api: Api) -> None:
    job_id = api.client.post("/grasp", headers=AUTH).json()["id"]

    def progress() -> None:
        time.sleep(0.2)
        job = api.store.get(job_id)
        for stage in ("perceive", "plan"):
            job = api.store.update(replace(job, status="executing", stage=stage))
            api.events.publish(job)
            time.sleep(0.05)
        api.events.publish(api.store.update(replace(job, status="aborted", reason="r")))

    threading.Thread(target=progress, daemon=True).start()
    with api.client.stream("GET", f"/grasp/{job_id}/events") as r:
        text = "".join(r.iter_text())
    seen = [(e["status"], e["stage"]) for e in _events(text)]
    assert seen == [
        ("accepted", None),
        ("executing", "perceive"),
        ("executing", "plan"),
        ("aborted", "plan"),
    ]


def test_livez_and_readyz(api: Api) -> None:
    assert api.client.get("/livez").json() == {"status": "ok"}
    r = api.client.get("/readyz")
    assert r.status_code == 503
    assert r.json() == {"ready": False, "alive": ["api"], "missing": ["arm_driver", "perception"]}
    api.presence.alive = frozenset({"api", "perception", "arm_driver"})
    r = api.client.get("/readyz")
    assert r.status_code == 200 and r.json()["ready"] is True


def test_wrong_method_lists_every_allowed_one(api: Api) -> None:
    r = api.client.put("/grasp")
    assert r.status_code == 405
    assert set(r.headers["allow"].split(", ")) == {"GET", "POST"}


def test_openapi_documents_the_contract(api: Api) -> None:
    doc = api.client.get("/openapi.json").json()
    post = doc["paths"]["/grasp"]["post"]
    assert {"202", "401", "409", "422"} <= set(post["responses"])
    assert "Location" in post["responses"]["202"]["headers"]
    events = doc["paths"]["/grasp/{job_id}/events"]["get"]["responses"]
    assert "itemSchema" in events["200"]["content"]["text/event-stream"]
    statuses = doc["components"]["schemas"]["JobOut"]["properties"]["status"]["enum"]
    assert statuses == ["accepted", "executing", "canceling", "succeeded", "canceled", "aborted"]
