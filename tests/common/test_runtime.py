"""runtime.json: how client commands find a running instance, and what flags override."""

from __future__ import annotations

import argparse
import os
import subprocess
from pathlib import Path

from stair_grasp.common import runtime


def _args(parser_args: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    runtime.add_client_args(parser)
    return parser.parse_args(parser_args)


def test_write_read_remove(tmp_path: Path) -> None:
    rt = runtime.Runtime(pid=os.getpid(), profile="sim", bus_port=17000, http_port=18000)
    runtime.write(tmp_path, rt)
    assert runtime.read(tmp_path) == rt
    assert runtime.running(tmp_path) == rt
    runtime.remove(tmp_path, pid=os.getpid() + 1)  # someone else's: kept
    assert runtime.read(tmp_path) == rt
    runtime.remove(tmp_path, pid=os.getpid())
    assert runtime.read(tmp_path) is None


def test_a_dead_instance_is_not_running(tmp_path: Path) -> None:
    proc = subprocess.Popen(["true"])
    proc.wait()
    runtime.write(tmp_path, runtime.Runtime(pid=proc.pid, profile="sim"))
    assert runtime.read(tmp_path) is not None
    assert runtime.running(tmp_path) is None
    assert not runtime.pid_alive(proc.pid)
    assert runtime.pid_alive(os.getpid())


def test_unreadable_runtime_is_none(tmp_path: Path) -> None:
    (tmp_path / runtime.RUNTIME_FILE).write_text("{not json")
    assert runtime.read(tmp_path) is None
    (tmp_path / runtime.RUNTIME_FILE).write_text('{"pid": 1, "unknown": 2}')
    assert runtime.read(tmp_path) is None


def test_clients_use_the_instance_then_the_flags(tmp_path: Path) -> None:
    runtime.write(
        tmp_path,
        runtime.Runtime(pid=1, profile="sim", robot="wam2", bus_port=17001, http_port=18001),
    )
    args = _args(["--data-dir", str(tmp_path)])
    assert runtime.bus_config(args).endpoint == "tcp/127.0.0.1:17001"
    assert runtime.bus_config(args).robot == "wam2"
    assert runtime.http_url(args) == "http://127.0.0.1:18001"
    args = _args(["--data-dir", str(tmp_path), "--bus-port", "17002", "--http-port", "18002"])
    assert runtime.bus_config(args).endpoint == "tcp/127.0.0.1:17002"
    assert runtime.http_url(args) == "http://127.0.0.1:18002"


def test_without_an_instance_the_documented_defaults_apply(tmp_path: Path) -> None:
    args = _args(["--data-dir", str(tmp_path / "empty")])
    assert runtime.bus_config(args).endpoint == "tcp/127.0.0.1:7447"
    assert runtime.http_url(args) == "http://127.0.0.1:8765"
