"""The executive driving the real arm driver (ArmService over real CAN frames to the virtual
pucks of the arm driver's tests), with perception and planner doubles, on a real Zenoh bus."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "arm_driver"))  # the driver tests' helpers
from api_fakes import FakeCell
from arm_fakes import fake_gravity, running_sim
from helpers import wait_until

from stair_grasp.api.events import JobEvents
from stair_grasp.api.executive import NEEDS, Executive
from stair_grasp.api.models import GraspRequest
from stair_grasp.api.presence import Presence
from stair_grasp.api.settings import ExecutiveSettings
from stair_grasp.api.store import JobRow, JobStore
from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL
from stair_grasp.arm_driver.service import ArmService
from stair_grasp.common.bus import Bus
from stair_grasp.deploy.router import router_in_thread
from stair_grasp.schemas import ArmState, keys

pytestmark = pytest.mark.integration

Q0 = np.array([0.0, -1.0, 0.0, 2.0, 0.0, 0.5, 0.0])
#: The virtual pucks' arm has no weight in it (the driver runs on `fake_gravity`): the executive
#: cannot weigh a load from its torques, so the weight check is off here.
SETTINGS = ExecutiveSettings(
    scene_timeout=2.0, command_margin=3.0, hand_timeout=10.0, verify_min_mass=-np.inf
)


class Cell:
    def __init__(self, fakes: FakeCell, store: JobStore, executive: Executive, arm: object):
        self.fakes, self.store, self.executive, self.arm = fakes, store, executive, arm

    def run(self, after: str = "place") -> JobRow:
        job, _ = self.store.create(GraspRequest(after=after, attempts=1).model_dump())
        self.executive.submit(job)
        assert wait_until(lambda: self.store.get(job.id).finished, 30), self.store.get(job.id)
        return self.store.get(job.id)


@pytest.fixture
def cell(tmp_path: Path) -> Iterator[Cell]:
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    stop_driver = threading.Event()
    with router_in_thread() as config, running_sim(Q0) as sim:
        driver = ArmService(sim.settings, config, gravity=fake_gravity)
        runner = threading.Thread(target=driver.run, args=(stop_driver,), daemon=True)
        runner.start()
        fakes = FakeCell(config, driver=False)
        bus = Bus("api", config)
        modes: list[str] = []
        bus.subscribe(keys.ARM_STATE, ArmState, lambda s: modes.append(s.mode))
        store = JobStore(tmp_path / "jobs.sqlite3")
        presence = Presence(bus, period=0.05)
        executive = Executive(bus, store, JobEvents(), presence, SETTINGS)
        executive.start()
        try:
            assert wait_until(lambda: not presence.missing(NEEDS), 5)
            assert wait_until(lambda: bool(modes) and modes[-1] == "hold", 10), modes[-1:]
            yield Cell(fakes, store, executive, sim.arm)
        finally:
            executive.close()
            presence.close()
            bus.close()
            fakes.close()
            stop_driver.set()
            runner.join(timeout=5)
            driver.close()
            store.close()
    sys.setswitchinterval(before)


def test_a_grasp_runs_through_the_real_driver_and_the_arm_ends_where_it_began(cell: Cell) -> None:
    cell.arm.finger_block = np.array([1.2, 1.25, 1.1, np.inf])  # type: ignore[attr-defined]
    job = cell.run()
    assert job.status == "succeeded", job.reason
    assert set(job.timings) == {"perceive", "plan", "move", "grasp", "lift", "verify", "place"}
    # out along the plan and back: the arm ends where the motion plan began
    np.testing.assert_allclose(cell.arm.q, cell.fakes.start, atol=0.02)  # type: ignore[attr-defined]


def test_fingers_closing_on_nothing_abort_with_the_real_driver(cell: Cell) -> None:
    job = cell.run()
    assert job.status == "aborted" and job.stage == "grasp", job.reason
    assert "closed on nothing" in job.reason


def test_cancel_mid_approach_stops_the_real_arm(cell: Cell) -> None:
    cell.fakes.segment_time = {"approach": 4.0}
    job, _ = cell.store.create(GraspRequest(attempts=1).model_dump())
    cell.executive.submit(job)
    approach = f"{job.id}-approach"

    def seen(state: str) -> bool:
        return any(st.id == approach and st.state == state for st in cell.fakes.statuses)

    assert wait_until(lambda: seen("executing"), 10)
    time.sleep(0.5)  # well into the approach
    cell.executive.cancel(job.id)
    assert wait_until(lambda: cell.store.get(job.id).finished, 5)
    done = cell.store.get(job.id)
    assert done.status == "canceled" and done.stage == "move", done.reason
    assert seen("canceled")  # the driver stopped the approach itself
    held = cell.arm.q.copy()  # type: ignore[attr-defined]
    time.sleep(0.5)
    np.testing.assert_allclose(cell.arm.q, held, atol=0.01)  # type: ignore[attr-defined]
