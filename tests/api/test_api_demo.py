"""`stair-grasp demo` against the API process, a simulator double and the executive's doubles."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from api_fakes import FakeCell, Server

from stair_grasp.api.demo import run_demo, table
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy.router import router_in_thread
from stair_grasp.schemas import SimReset, SimStatus, keys

pytestmark = pytest.mark.integration


@pytest.fixture
def bus_config() -> Iterator[BusConfig]:
    with router_in_thread() as config:
        yield config


def test_demo_lays_out_scenes_and_grasps_in_each(bus_config: BusConfig, tmp_path: Path) -> None:
    resets: list[SimReset] = []

    def reset(req: SimReset) -> SimStatus:
        resets.append(req)
        cell.on_table = True  # a new layout: an object on the table again
        return SimStatus(ok=True, objects=[f"box_{req.seed}"])

    cell = FakeCell(bus_config)
    simulator = Bus("simulator", bus_config)
    simulator.serve(keys.SIM_RESET, SimReset, reset)
    server = Server(bus_config, tmp_path)
    try:
        token = server.auth["Authorization"].removeprefix("Bearer ")
        runs = run_demo(
            bus_config, server.url, token, scenes=2, seed=4, kind="single", after="hold", settle=0.2
        )
    finally:
        server.stop()
        simulator.close()
        cell.close()
    assert [(r.kind, r.seed) for r in resets] == [("single", 4), ("single", 5)]
    assert [run.job["status"] for run in runs] == ["succeeded", "succeeded"], table(runs)
    text = table(runs)
    assert "box_4" in text and "box_5" in text and text.endswith("2 of 2 grasps succeeded")
