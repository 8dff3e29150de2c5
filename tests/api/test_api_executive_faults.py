"""The executive when a service leaves the bus: each test gets its own doubles."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from api_fakes import Rig, running_rig
from helpers import wait_until

pytestmark = pytest.mark.integration


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    with running_rig(tmp_path) as rig:
        yield rig


def test_a_missing_service_aborts_at_once(rig: Rig) -> None:
    rig.cell.kill("grasp_planner")
    assert wait_until(lambda: "grasp_planner" in rig.presence.missing(["grasp_planner"]), 3)
    t0 = time.monotonic()
    job = rig.finish(rig.submit(), timeout=2.0)
    assert time.monotonic() - t0 < 1.0
    assert job.status == "aborted"
    assert "no grasp_planner on the bus" in job.reason
    assert rig.cell.commands == []
    rig.bus.health.state = "ok"
    health = rig.bus.health.snapshot()  # what `stair-grasp status` shows for the api
    assert health.missing == ["grasp_planner: not on the bus"] and health.state == "degraded"


def test_perception_dying_mid_job_aborts_with_its_name(rig: Rig) -> None:
    rig.cell.publish_scenes = False  # the job waits in perceive
    job_id = rig.submit()
    assert wait_until(lambda: rig.store.get(job_id).stage == "perceive", 3)
    rig.cell.kill("perception")
    job = rig.finish(job_id, timeout=3.0)
    assert job.status == "aborted" and job.stage == "perceive"
    # its leaving, not the scene timeout (whose reason differs), ended the job
    assert "no perception on the bus during perceive" in job.reason
