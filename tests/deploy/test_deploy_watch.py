"""`stair-grasp watch`: every message on the bus, decoded for a person."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy import watch
from stair_grasp.schemas import ArmState, Heartbeat, PointCloud, encode, keys


def _cloud() -> PointCloud:
    return PointCloud(
        stamp=1.5, seq=7, sensor="tof", frame_id="base", points=np.zeros((1000, 3), np.float32)
    )


def test_describe_names_key_schema_and_fields_with_arrays_by_dtype_and_shape() -> None:
    line = watch.describe("stair/wam1/perception/cloud", "", encode(_cloud()))
    assert line.startswith("stair/wam1/perception/cloud  stair.PointCloud/1  ")
    assert "points=<f4[1000, 3]" in line and "seq=7" in line and "sensor='tof'" in line
    state = ArmState(
        stamp=1797167270.6063,
        seq=1,
        positions=np.arange(7.0),
        velocities=np.zeros(7),
        torques=np.zeros(7),
        hand=np.zeros(4),
        mode="hold",
    )
    line = watch.describe("k", "", encode(state))
    assert "positions=<f8[7] [0., 1., 2., 3., 4., 5., 6.]" in line and "mode='hold'" in line
    assert "stamp=1797167270.606 " in line  # a Unix time keeps its milliseconds


def test_describe_reports_undecodable_payloads() -> None:
    line = watch.describe("stair/wam1/x", "text/plain", b"hello")
    assert "undecodable" in line and "text/plain" in line and "5 B" in line


def test_full_key() -> None:
    assert watch.full_key("wam1", "arm/state") == "stair/wam1/arm/state"
    assert watch.full_key("wam1", "stair/wam2/**") == "stair/wam2/**"


@pytest.mark.integration
def test_watch_sees_messages_and_declared_encodings(bus_config: BusConfig) -> None:
    with Bus("api", bus_config) as bus:
        pub = bus.publisher(keys.EXECUTIVE_HEARTBEAT, Heartbeat)
        session = watch.open_session(bus_config)
        try:
            assert "api" in watch.alive(session, "wam1")
            stop = threading.Event()

            def beat() -> None:
                seq = 0
                while not stop.wait(0.02):
                    seq += 1
                    pub.put(Heartbeat(stamp=time.time(), seq=seq, source="api"))

            threading.Thread(target=beat, daemon=True).start()
            got = list(watch.samples(session, watch.full_key("wam1", "executive/*"), 3.0, 2))
            stop.set()
        finally:
            session.close()  # type: ignore[no-untyped-call]
    assert len(got) == 2
    key, encoding, payload = got[0]
    assert key == "stair/wam1/executive/heartbeat"
    assert encoding == "application/msgpack;schema=stair.Heartbeat/1"
    assert "stair.Heartbeat/1" in watch.describe(key, encoding, payload)
