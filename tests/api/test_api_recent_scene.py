"""A first try may plan on a scene captured just before the request, if the arm held still since.

The doubles of test_api_executive.py with `scene_max_age` on; perception goes quiet before each
job, so a job can only plan on a scene published before its request.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from api_fakes import SETTINGS, Rig, running_rig
from helpers import wait_until

pytestmark = pytest.mark.integration

MAX_AGE = 0.5


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    settings = replace(SETTINGS, scene_max_age=MAX_AGE)
    with running_rig(Path(tmp_path_factory.mktemp("recent")), settings) as rig:
        yield rig


@pytest.fixture
def rig(shared: Rig) -> Rig:
    shared.cell.reset()
    time.sleep(0.1)  # a scene of the reset cell
    return shared


def test_a_first_try_plans_on_the_scene_captured_just_before_the_request(rig: Rig) -> None:
    rig.cell.publish_scenes = False
    job_id = rig.submit(after="hold")
    assert wait_until(lambda: rig.store.get(job_id).stage not in ("", "perceive"), 2.0)
    rig.cell.publish_scenes = True  # for the verify after the lift
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    assert job.timings["perceive"] < 0.05


def test_a_scene_older_than_the_limit_is_not_taken(rig: Rig) -> None:
    rig.cell.publish_scenes = False
    time.sleep(MAX_AGE + 0.1)
    job = rig.finish(rig.submit(after="hold"))
    assert job.status == "aborted" and job.stage == "perceive", job.reason


def test_a_scene_captured_before_the_arm_last_moved_is_not_taken(rig: Rig) -> None:
    rig.cell.publish_scenes = False
    rig.cell.velocities = np.full(7, 0.2)  # rad/s: the arm moves after the last scene
    time.sleep(0.1)
    rig.cell.velocities = np.zeros(7)
    time.sleep(0.05)
    job = rig.finish(rig.submit(after="hold"))
    assert job.status == "aborted" and job.stage == "perceive", job.reason


def test_a_second_try_waits_for_a_scene_after_the_first(rig: Rig) -> None:
    rig.cell.empty_closes = 1  # the first try closes on nothing
    rig.cell.publish_scenes = False
    job = rig.finish(rig.submit(after="hold", attempts=2))
    assert job.status == "aborted" and job.stage == "perceive", job.reason
    assert len(job.attempts) == 1
