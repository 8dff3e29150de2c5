"""The API service as a process on a free port: restart recovery, and schemathesis against it."""

from __future__ import annotations

import shutil
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from api_fakes import Server
from helpers import wait_until

from stair_grasp.api.store import JobStore
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy.router import router_in_thread

pytestmark = pytest.mark.integration

SERVICES = ("perception", "grasp_planner", "arm_driver")


@pytest.fixture(scope="module")
def bus_config() -> Iterator[BusConfig]:
    with router_in_thread() as config:
        present = [Bus(name, config) for name in SERVICES]  # liveliness only: they never answer
        yield config
        for bus in present:
            bus.close()


def test_a_job_running_when_the_process_died_is_aborted_at_restart(
    bus_config: BusConfig, tmp_path: Path
) -> None:
    server = Server(bus_config, tmp_path, STAIR_EXEC_SCENE_TIMEOUT="60")
    try:
        r = httpx.post(f"{server.url}/grasp", headers=server.auth)
        job_url = server.url + r.headers["location"]
        assert wait_until(lambda: httpx.get(job_url).json()["stage"] == "perceive", 5)
    finally:
        server.stop(signal.SIGKILL)
    again = Server(bus_config, tmp_path)
    try:
        job = httpx.get(again.url + r.headers["location"]).json()
        assert job["status"] == "aborted"
        assert "stopped while this job was executing at stage perceive" in job["reason"]
        assert "not resumed" in job["reason"]
        second = httpx.post(f"{again.url}/grasp", headers=again.auth).headers["location"]
        assert wait_until(lambda: httpx.get(again.url + second).json()["stage"] == "perceive", 5)
    finally:
        assert again.stop() == 0  # a clean stop on SIGTERM
    store = JobStore(tmp_path / "jobs.sqlite3")
    stopped = store.get(second.rsplit("/", 1)[1])
    assert stopped.status == "aborted"
    assert stopped.reason == "the API service stopped during perceive; the arm holds"


@pytest.mark.skipif(shutil.which("schemathesis") is None, reason="schemathesis CLI not installed")
def test_schemathesis_finds_no_server_error_nor_schema_violation(
    bus_config: BusConfig, tmp_path: Path
) -> None:
    server = Server(bus_config, tmp_path, STAIR_EXEC_SCENE_TIMEOUT="0.05")
    try:
        assert httpx.get(f"{server.url}/readyz").status_code == 200
        header = f"Authorization: {server.auth['Authorization']}"
        result = subprocess.run(
            [
                "schemathesis",
                "run",
                f"{server.url}/openapi.json",
                "--header",
                header,
                "--checks",
                "all",
                "--max-examples",
                "8",
                "--seed",
                "1",
                "--no-shrink",
                "--phases",
                "coverage,fuzzing,stateful",
                "--request-timeout",
                "10",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        # a failed check exits non-zero; a warning (under load, some operation answered only
        # 4xx in its few examples) replaces "No issues found" and is no failure
        assert result.returncode == 0, result.stdout[-4000:]
        assert "FAILURES" not in result.stdout, result.stdout[-4000:]
    finally:
        server.stop()
