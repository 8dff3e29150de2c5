"""`stair-grasp up` as a user runs it: real processes, then SIGINT; nothing may be left behind."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from helpers import free_port

pytestmark = pytest.mark.integration

FIXTURES = Path(__file__).parent / "fixture_services"


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().rsplit(") ", 1)[1][0] != "Z"
    except (OSError, IndexError):
        return False


def descendants(pid: int) -> set[int]:
    """Every process whose parent chain leads to `pid` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int(
                    (entry / "stat").read_text().rsplit(") ", 1)[1].split()[1]
                )
            except (OSError, IndexError, ValueError):
                continue
    out: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - out
        out |= frontier
    return out


class Up:
    """A `stair-grasp up` subprocess whose output is collected line by line."""

    def __init__(self, profile: Path, data_dir: Path) -> None:
        self.data_dir = data_dir
        self.bus_port, self.http_port = free_port(), free_port()
        env = {
            **os.environ,
            "PYTHONPATH": f"{FIXTURES}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        }
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "stair_grasp.deploy.cli",
                "up",
                "--profile",
                str(profile),
                "--data-dir",
                str(data_dir),
                "--bus-port",
                str(self.bus_port),
                "--http-port",
                str(self.http_port),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            if self.proc.poll() is not None:
                time.sleep(0.2)  # let the reader drain
                return any(text in line for line in self.lines)
            time.sleep(0.05)
        return False

    @property
    def output(self) -> str:
        return "\n".join(self.lines)


def _profile(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "test.toml"
    path.write_text('robot = "wam1"\n' + body)
    return path


@pytest.fixture
def up_runs(tmp_path: Path) -> Iterator[Up]:
    profile = _profile(
        tmp_path,
        """
[services.sleeper]
module = "stair_test_sleeper"
[services.ghost]
module = "stair_test_no_such_module"
[services.api]
module = "stair_grasp.api"
required = true
wait_alive = true
""",
    )
    up = Up(profile, tmp_path / "data")
    yield up
    if up.proc.poll() is None:
        up.proc.kill()
        up.proc.wait()


def test_up_serves_then_sigint_leaves_no_process(up_runs: Up) -> None:
    up = up_runs
    assert up.wait_for("running (test)", 30), up.output
    assert "SKIPPED ghost" in up.output
    assert "     api | " in up.output or " api | " in up.output  # lines carry the service's name
    procs = descendants(up.proc.pid)
    sleeper, grandchild = map(int, (up.data_dir / "sleeper.pids").read_text().split())
    assert {sleeper, grandchild} <= procs
    assert len(procs) >= 4  # router, sleeper, its child, api

    # the instance is found from its data dir alone
    cli = [sys.executable, "-m", "stair_grasp.deploy.cli"]
    token = subprocess.run(
        [*cli, "token", "--data-dir", str(up.data_dir)], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert (up.data_dir / "runtime.json").exists()
    url = f"http://127.0.0.1:{up.http_port}"
    r = httpx.post(f"{url}/grasp", headers={"Authorization": f"Bearer {token}"})
    assert r.status_code == 202
    job_url = url + r.headers["location"]
    deadline = time.monotonic() + 5
    while httpx.get(job_url).json()["status"] not in ("aborted", "succeeded"):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    job = httpx.get(job_url).json()
    assert job["status"] == "aborted" and "on the bus" in job["reason"]  # never a fake success
    grasp = subprocess.run(
        [*cli, "grasp", "--data-dir", str(up.data_dir)], capture_output=True, text=True, timeout=20
    )
    assert grasp.returncode == 1, grasp.stderr
    assert "accepted" in grasp.stdout and "aborted" in grasp.stdout and "on the bus" in grasp.stdout
    status = subprocess.run(
        [*cli, "status", "--data-dir", str(up.data_dir), "--wait", "1.2"],
        capture_output=True,
        text=True,
    )
    assert "api  ok" in status.stdout, status.stdout + status.stderr
    assert "ghost" in status.stdout and "SKIPPED" in status.stdout
    second = subprocess.run(
        [
            *cli,
            "up",
            "--data-dir",
            str(up.data_dir),
            "--bus-port",
            str(free_port()),
            "--http-port",
            str(free_port()),
        ],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert second.returncode == 1 and "already runs" in second.stdout

    up.proc.send_signal(signal.SIGINT)
    assert up.proc.wait(timeout=20) == 0, up.output
    assert up.wait_for("stopping router", 1)
    order = [line.split("stopping ")[1] for line in up.lines if "up | stopping " in line]
    assert order == ["api", "sleeper", "router"]
    time.sleep(0.2)
    assert [p for p in procs if alive(p)] == []
    assert not (up.data_dir / "runtime.json").exists()


def test_a_service_that_keeps_dying_fails_the_up(tmp_path: Path) -> None:
    profile = _profile(
        tmp_path,
        """
[services.crasher]
module = "stair_test_crasher"
restarts = 1
""",
    )
    up = Up(profile, tmp_path / "data")
    assert up.proc.wait(timeout=30) == 1
    assert up.wait_for("gave up", 1), up.output
    assert "crasher exited with code 3; restart 1 of 1" in up.output
    assert "FAILED: crasher exited with code 3, 2 time(s); gave up" in up.output
    assert up.output.count("crasher dying") == 2
    assert descendants(up.proc.pid) == set()


def test_a_missing_required_module_is_reported_not_waited_for(tmp_path: Path) -> None:
    profile = _profile(
        tmp_path,
        """
[services.api]
module = "stair_test_no_such_module"
required = true
wait_alive = true
""",
    )
    t0 = time.monotonic()
    up = Up(profile, tmp_path / "data")
    assert up.proc.wait(timeout=20) == 1
    assert time.monotonic() - t0 < 10
    assert up.wait_for("module stair_test_no_such_module is not installed", 1), up.output


def test_a_second_ctrl_c_kills_what_will_not_stop(tmp_path: Path) -> None:
    profile = _profile(
        tmp_path,
        """
[services.stubborn]
module = "stair_test_stubborn"
""",
    )
    up = Up(profile, tmp_path / "data")
    assert up.wait_for("running (test)", 20) and up.wait_for("stubborn up", 10), up.output
    procs = descendants(up.proc.pid)
    up.proc.send_signal(signal.SIGINT)
    assert up.wait_for("stopping stubborn", 5)
    time.sleep(0.3)
    assert up.proc.poll() is None  # still waiting for it
    t0 = time.monotonic()
    up.proc.send_signal(signal.SIGINT)
    assert up.proc.wait(timeout=5) == 0
    assert time.monotonic() - t0 < 2.0
    time.sleep(0.2)
    assert [p for p in procs if alive(p)] == []


def test_a_port_is_free_despite_connections_in_time_wait_but_not_while_listened_on() -> None:
    from stair_grasp.deploy.launcher import port_free

    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert not port_free(port)
        with socket.create_connection(("127.0.0.1", port)) as client:
            accepted, _ = server.accept()
            accepted.close()  # the server's side closes first: its port enters TIME_WAIT
            client.recv(1)
    assert port_free(port)
