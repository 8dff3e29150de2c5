"""The bus between real processes through a real router: typed messages, bad input, presence."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from stair_grasp import schemas
from stair_grasp.common.bus import Bus, BusConfig, BusTimeoutError

pytestmark = pytest.mark.integration

PEER = textwrap.dedent(
    """
    import sys, time, numpy as np
    from stair_grasp import schemas
    from stair_grasp.common.bus import Bus, BusConfig
    bus = Bus("perception", BusConfig.from_env())
    bus.serve("planner/plan", schemas.PlanRequest,
              lambda r: schemas.GraspList(request_id=r.request_id, stamp=0.0, reason="echo"))
    pub = bus.publisher("perception/cloud", schemas.PointCloud, large=True)
    bus.wait_for({"api"}, 10)
    time.sleep(0.3)
    for seq in range(3):
        pub.put(schemas.PointCloud(stamp=time.time(), seq=seq, sensor="tof", frame_id="base",
                                   points=np.full((100_000, 3), seq, np.float32)))
    bus._session.put(bus.key("perception/cloud"), b"\\x93not a message")
    sys.stdin.readline()
    bus.close()
    """
)


def _wait(predicate, timeout: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_two_processes_exchange_messages_and_skip_bad_ones(router: BusConfig) -> None:
    got: list[schemas.PointCloud] = []
    with Bus("api", router) as bus:
        bus.subscribe("perception/cloud", schemas.PointCloud, got.append)
        peer = subprocess.Popen(
            [sys.executable, "-c", PEER],
            env={**os.environ, **router.env()},
            stdin=subprocess.PIPE,
            text=True,
        )
        try:
            assert _wait(lambda: len(got) == 3), f"received {len(got)} clouds"
            assert [int(c.points[0, 0]) for c in got] == [0, 1, 2]
            assert got[0].points.shape == (100_000, 3)
            assert _wait(lambda: any(k.startswith("bad_messages/") for k in bus.health.counts()))
            reply = bus.request(
                "planner/plan", schemas.PlanRequest(request_id="q"), schemas.GraspList
            )
            assert (reply.request_id, reply.reason) == ("q", "echo")
            assert bus.alive() == {"api", "perception"}
        finally:
            assert peer.stdin is not None
            peer.stdin.write("\n")
            peer.stdin.flush()
            peer.wait(timeout=10)
        assert _wait(lambda: bus.alive(timeout=0.3) == {"api"}, timeout=5)


def test_request_errors_are_typed(router: BusConfig) -> None:
    with Bus("api", router) as client, Bus("grasp_planner", router) as server:
        server.serve(
            "planner/plan",
            schemas.PlanRequest,
            lambda r: schemas.GraspList(request_id=r.request_id, stamp=0.0),
        )
        with pytest.raises(BusTimeoutError, match="no reply"):
            client.request(
                "planner/nobody",
                schemas.PlanRequest(request_id="x"),
                schemas.GraspList,
                timeout=0.3,
            )
        junk = client._session.get(client.key("planner/plan"), payload=b"junk", timeout=2)
        replies = list(junk)
        assert replies and replies[0].err is not None
        assert "bad request" in replies[0].err.payload.to_bytes().decode()
        assert _wait(
            lambda: server.health.counts().get("bad_messages/stair/test/planner/plan", 0) >= 1
        )


def test_handlers_never_run_on_the_zenoh_thread(router: BusConfig) -> None:
    threads: list[str] = []
    with Bus("api", router) as bus:
        bus.subscribe(
            "executive/heartbeat",
            schemas.Heartbeat,
            lambda m: threads.append(threading.current_thread().name),
        )
        pub = bus.publisher("executive/heartbeat", schemas.Heartbeat)
        time.sleep(0.2)
        pub.put(schemas.Heartbeat(stamp=0.0, seq=1, source="t"))
        assert _wait(lambda: bool(threads))
    assert threads[0].startswith("sub:stair/test/executive/heartbeat")


def test_config_round_trips_through_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    config = BusConfig(robot="wam2", endpoint="tcp/127.0.0.1:9999")
    for name, value in config.env().items():
        monkeypatch.setenv(name, value)
    assert BusConfig.from_env() == config
    cloud = schemas.PointCloud(
        stamp=0.0, seq=0, sensor="s", frame_id="base", points=np.zeros((1, 3), np.float32)
    )
    assert cloud.encoding() == "application/msgpack;schema=stair.PointCloud/1"
