"""`stair-grasp demo` against the API process, a simulator double and the executive's doubles."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest
from api_fakes import FakeCell, Server

from stair_grasp.api.demo import DemoRun, run_demo, table, wait_for_hold
from stair_grasp.api.waiting import Latest
from stair_grasp.common.bus import Bus, BusConfig, BusError
from stair_grasp.common.robot import params
from stair_grasp.schemas import ArmState, CameraView, SimReset, SimStatus, keys

pytestmark = pytest.mark.integration

Reset = Callable[[FakeCell, SimReset], SimStatus]


@contextmanager
def demo_cell(
    bus_config: BusConfig, tmp_path: Path, on_reset: Reset
) -> Iterator[tuple[FakeCell, Server, str]]:
    """The executive's doubles with the arm at home, a simulator double answering each reset with
    `on_reset(cell, request)`, and the API server; yields those and the bearer token."""
    cell = FakeCell(bus_config)
    cell.positions = params.WAM_HOME.copy()  # where a reset puts the arm
    simulator = Bus("simulator", bus_config)
    simulator.serve(keys.SIM_RESET, SimReset, lambda req: on_reset(cell, req))
    server = Server(bus_config, tmp_path)
    try:
        yield cell, server, server.auth["Authorization"].removeprefix("Bearer ")
    finally:
        server.stop()
        simulator.close()
        cell.close()


def test_demo_lays_out_scenes_and_grasps_in_each(bus_config: BusConfig, tmp_path: Path) -> None:
    resets: list[SimReset] = []

    def reset(cell: FakeCell, req: SimReset) -> SimStatus:
        resets.append(req)
        cell.on_table = True  # a new layout: an object on the table again
        cell.positions = params.WAM_HOME.copy()
        cell.mode, cell.mode_until = "fault", time.monotonic() + 0.3  # the arm jumped home
        return SimStatus(ok=True, objects=[f"box_{req.seed}"])

    with demo_cell(bus_config, tmp_path, reset) as (_, server, token):
        runs = run_demo(
            bus_config, server.url, token, scenes=2, seed=4, kind="single", after="hold", settle=0.2
        )
    assert [(r.kind, r.seed) for r in resets] == [("single", 4), ("single", 5)]
    assert [run.job["status"] for run in runs] == ["succeeded", "succeeded"], table(runs)
    text = table(runs)
    assert "box_4" in text and "box_5" in text and text.endswith("2 of 2 grasps succeeded")


def test_the_demo_lays_a_scene_out_again_when_the_arm_sags_away_from_home(
    bus_config: BusConfig, tmp_path: Path
) -> None:
    """The first reset leaves the arm holding 0.3 rad off home (it sagged while the pucks were
    idle after the jump); the second puts it home, and only then does the job start."""
    resets: list[SimReset] = []
    sagged = params.WAM_HOME + np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    home_from = [2]  # the reset from which on the arm comes home

    def reset(cell: FakeCell, req: SimReset) -> SimStatus:
        resets.append(req)
        cell.positions = params.WAM_HOME.copy() if len(resets) >= home_from[0] else sagged
        cell.on_table = True
        return SimStatus(ok=True, objects=["box_0"])

    with demo_cell(bus_config, tmp_path, reset) as (_, server, token):
        runs = run_demo(
            bus_config, server.url, token, scenes=1, seed=0, kind="single", after="hold", settle=0.0
        )
        home_from[0] = 99  # and resets that never bring it home are an error
        with pytest.raises(BusError, match=r"holds 0.30 rad from home \(joint 4\) after 3 resets"):
            run_demo(bus_config, server.url, token, scenes=1, seed=1, kind="single", after="hold")
    assert len(resets) == 2 + 3
    assert [run.job["status"] for run in runs] == ["succeeded"], table(runs)


def state(mode: str) -> ArmState:
    z = np.zeros(7)
    return ArmState(
        stamp=0.0, seq=0, positions=z, velocities=z, torques=z, hand=np.zeros(4), mode=mode
    )


def test_the_demo_waits_for_the_arm_to_hold_steadily_after_a_reset() -> None:
    arm: Latest[ArmState] = Latest()
    arm.put(state("hold"))  # from before the reset: not taken
    since = time.monotonic()
    with pytest.raises(TimeoutError, match="does not hold 0 s after the reset"):
        wait_for_hold(arm, since, 0.1, steady=0.0)
    arm.put(state("fault"))
    with pytest.raises(TimeoutError, match="mode fault"):
        wait_for_hold(arm, since, 0.1, steady=0.0)
    arm.put(state("hold"))
    with pytest.raises(TimeoutError):  # holds, but not for as long as asked
        wait_for_hold(arm, since, 0.2, steady=0.5)
    t0 = time.monotonic()
    assert wait_for_hold(arm, since, 1.0, steady=0.3).mode == "hold"
    assert time.monotonic() - t0 >= 0.3


def test_a_job_over_its_timeout_is_canceled_and_recorded_or_raised(
    bus_config: BusConfig, tmp_path: Path
) -> None:
    def reset(cell: FakeCell, req: SimReset) -> SimStatus:
        return SimStatus(ok=True, objects=["box_0"])

    with demo_cell(bus_config, tmp_path, reset) as (cell, server, token):
        cell.segment_time["approach"] = 30.0  # a job that would run far past its timeout

        def demo(record_timeouts: bool) -> list[DemoRun]:
            return run_demo(
                bus_config, server.url, token, scenes=1, seed=0, kind="single", after="hold",
                settle=0.0, job_timeout=1.0, record_timeouts=record_timeouts,
            )  # fmt: skip

        runs = demo(record_timeouts=True)
        with pytest.raises(TimeoutError, match="did not finish in 1 s"):
            demo(record_timeouts=False)
    assert len(runs) == 1 and runs[0].timed_out
    assert runs[0].job["status"] == "canceled", table(runs)


def test_the_demo_tells_each_stage_and_draws_the_chosen_grasp(
    bus_config: BusConfig, tmp_path: Path
) -> None:
    """The planner double's grasp (0.6, 0, 0.12), palm down, under a camera looking down at it;
    the second scene's camera sends no image, so its job is followed without a picture."""
    down = np.array([[1.0, 0, 0, 0.6], [0, -1.0, 0, 0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]])
    K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
    seen: list[tuple[int, str, str | None]] = []

    def reset(cell: FakeCell, req: SimReset) -> SimStatus:
        image = np.zeros((120, 160, 3), np.uint8) if req.seed == 0 else None
        cell.cameras = [CameraView(name="stereo", K=K, T_base_cam=down, image=image)]
        cell.on_table = True  # a new layout: an object on the table again
        cell.positions = params.WAM_HOME.copy()
        return SimStatus(ok=True, objects=[f"box_{req.seed}"])

    with demo_cell(bus_config, tmp_path, reset) as (cell, server, token):
        cell.segment_time.update(approach=0.6, lift=0.6)  # long enough for the 0.2 s polls
        runs = run_demo(
            bus_config, server.url, token, scenes=2, seed=0, kind="single", after="hold",
            settle=0.3, pictures=tmp_path / "pictures",
            on_progress=lambda seed, job: seen.append((seed, job["status"], job["stage"])),
        )  # fmt: skip
    assert [run.job["status"] for run in runs] == ["succeeded", "succeeded"], table(runs)
    order = [None, "perceive", "plan", "move", "grasp", "lift", "verify", "done"]
    first = [order.index(stage) for seed, _, stage in seen if seed == 0]
    assert first == sorted(set(first))  # each change once, in the executive's order
    assert {order.index("move"), order.index("lift"), order.index("done")} <= set(first)
    assert seen[-1][:2] == (1, "succeeded")
    assert runs[0].picture == tmp_path / "pictures" / "seed-0.png"
    assert cv2.imread(str(runs[0].picture)).any()  # the hand drawn into the black image
    assert runs[1].picture is None and not (tmp_path / "pictures" / "seed-1.png").exists()
