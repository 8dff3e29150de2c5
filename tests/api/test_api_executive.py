"""The executive against perception, planner and driver doubles on a real Zenoh bus."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from api_fakes import CLOSED, FakeCell, free_port, wait_until

from stair_grasp.api.events import JobEvents
from stair_grasp.api.executive import Executive
from stair_grasp.api.presence import Presence
from stair_grasp.api.settings import ExecutiveSettings
from stair_grasp.api.store import JobRow, JobStore
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy.router import run_router
from stair_grasp.schemas import GraspJob, keys

pytestmark = pytest.mark.integration

SETTINGS = ExecutiveSettings(
    scene_timeout=1.0, command_margin=1.0, hand_timeout=1.0, plan_timeout=2.0, motion_timeout=2.0
)


@pytest.fixture(scope="module")
def bus_config() -> Iterator[BusConfig]:
    config = BusConfig(robot="wam1", endpoint=f"tcp/127.0.0.1:{free_port()}")
    stop = threading.Event()
    router = threading.Thread(target=run_router, args=(config, stop), daemon=True)
    router.start()
    time.sleep(0.2)
    yield config
    stop.set()
    router.join(timeout=2.0)


@dataclass
class Rig:
    cell: FakeCell
    store: JobStore
    executive: Executive
    presence: Presence
    published: list[GraspJob]

    def submit(self, after: str = "place") -> str:
        job, _ = self.store.create({"after": after, "planner": "prm", "scene": "latest"})
        self.executive.submit(job)
        return job.id

    def finish(self, job_id: str, timeout: float = 8.0) -> JobRow:
        assert wait_until(lambda: self.store.get(job_id).finished, timeout), self.store.get(job_id)
        return self.store.get(job_id)


@pytest.fixture
def rig(bus_config: BusConfig, tmp_path: Path) -> Iterator[Rig]:
    cell = FakeCell(bus_config)
    bus = Bus("api", bus_config)
    published: list[GraspJob] = []
    bus.subscribe(keys.EXECUTIVE_JOB, GraspJob, published.append, queue_size=256)
    store = JobStore(tmp_path / "jobs.sqlite3")
    presence = Presence(bus, period=0.05)
    executive = Executive(bus, store, JobEvents(), presence, SETTINGS)
    executive.start()
    assert wait_until(
        lambda: not presence.missing(("perception", "grasp_planner", "arm_driver")), 3
    )
    yield Rig(cell, store, executive, presence, published)
    executive.close()
    presence.close()
    cell.close()
    bus.close()
    store.close()


def _steps(rig: Rig, job_id: str) -> list[str]:
    return [c.removeprefix(f"{job_id}-") for c in rig.cell.commands]


def test_a_job_runs_every_stage_then_places_the_object(rig: Rig) -> None:
    rig.cell.segment_time = {"approach": 0.4}
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    assert job.stage == "done" and job.reason == ""
    assert _steps(rig, job_id) == [
        "hand-preshape",
        "pre_grasp",
        "approach",
        "hand-close",
        "lift",
        "place",
        "hand-open",
        "retreat",
        "return",
    ]
    assert len(set(rig.cell.commands)) == len(rig.cell.commands)  # nothing sent twice
    assert set(job.timings) == {"perceive", "plan", "move", "grasp", "lift", "verify", "place"}
    assert job.grasp is not None and job.grasp["rank"] == 1
    assert job.rejections == ["grasp 2: collides with the table"]
    # the heartbeat runs at >= 10 Hz while the arm moves
    beats = [b for b in rig.cell.beats if b > rig.cell.beats[0] + 0.05]
    assert len(beats) >= 10 * (beats[-1] - beats[0]) * 0.9
    assert wait_until(lambda: rig.published and rig.published[-1].status == "succeeded", 2)
    assert {m.stage for m in rig.published if m.id == job_id} >= {"perceive", "lift", "done"}


def test_hold_keeps_the_object_after_the_lift(rig: Rig) -> None:
    job_id = rig.submit(after="hold")
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    assert _steps(rig, job_id) == ["hand-preshape", "pre_grasp", "approach", "hand-close", "lift"]
    assert "place" not in job.timings


def test_a_missing_service_aborts_at_once(rig: Rig) -> None:
    rig.cell.kill("grasp_planner")
    assert wait_until(lambda: "grasp_planner" in rig.presence.missing(["grasp_planner"]), 3)
    t0 = time.monotonic()
    job = rig.finish(rig.submit(), timeout=2.0)
    assert time.monotonic() - t0 < 1.0
    assert job.status == "aborted"
    assert "no grasp_planner on the bus" in job.reason
    assert rig.cell.commands == []


def test_cancel_stops_the_arm_mid_approach(rig: Rig) -> None:
    rig.cell.segment_time = {"approach": 5.0}
    job_id = rig.submit()
    assert wait_until(lambda: f"{job_id}-approach" in rig.cell.commands, 5)
    canceling = rig.executive.cancel(job_id)
    assert canceling.status == "canceling"
    job = rig.finish(job_id, timeout=3.0)
    assert job.status == "canceled" and job.stage == "move"
    assert [c.id for c in rig.cell.cancels] == [f"{job_id}-approach"]
    assert _steps(rig, job_id)[-1] == "approach"  # nothing after the cancel


def test_perception_dying_mid_job_aborts_with_its_name(rig: Rig) -> None:
    rig.cell.publish_scenes = False  # the job waits in perceive
    job_id = rig.submit()
    assert wait_until(lambda: rig.store.get(job_id).stage == "perceive", 3)
    rig.cell.kill("perception")
    t0 = time.monotonic()
    job = rig.finish(job_id, timeout=3.0)
    assert time.monotonic() - t0 < 0.8
    assert job.status == "aborted" and job.stage == "perceive"
    assert "no perception on the bus during perceive" in job.reason


def test_an_unreachable_object_aborts_with_the_planners_reasons(rig: Rig) -> None:
    rig.cell.unreachable = True
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and job.stage == "plan"
    assert "no reachable grasp among 1: no IK for any grasp" in job.reason
    assert job.rejections == ["grasp 2: collides with the table"]
    assert rig.cell.commands == []


def test_no_grasp_aborts_with_the_planners_reason(rig: Rig) -> None:
    rig.cell.no_grasps = True
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and "no candidates" in job.reason


def test_a_lost_can_link_aborts_and_nothing_runs_after(rig: Rig) -> None:
    rig.cell.abort_segment = "approach"
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "move"
    assert "lost CAN link" in job.reason
    assert _steps(rig, job_id) == ["hand-preshape", "pre_grasp", "approach"]


def test_fingers_closing_on_nothing_abort_before_the_lift(rig: Rig) -> None:
    rig.cell.closed_fingers = (CLOSED, CLOSED, CLOSED)
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "grasp"
    assert "closed on nothing" in job.reason
    assert "lift" not in _steps(rig, job_id)


def test_an_object_left_on_the_table_fails_verify(rig: Rig) -> None:
    rig.cell.object_lifts = False
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "verify"
    assert "still stands on the table" in job.reason
    assert "place" not in _steps(rig, job_id)


def test_a_job_canceled_while_queued_never_runs(rig: Rig) -> None:
    rig.cell.segment_time = {"approach": 0.5}
    first = rig.submit()
    second = rig.submit()
    assert rig.executive.cancel(second).status == "canceled"
    assert rig.finish(first).status == "succeeded"
    time.sleep(0.2)
    assert not any(c.startswith(second) for c in rig.cell.commands)
