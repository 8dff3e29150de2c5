"""Where a running instance is: runtime.json in its data directory (ports, pid, robot).

`stair-grasp up` writes it; every client command reads it, so `--data-dir` alone finds the
instance and `--bus-port`/`--http-port` override what it says. Default ports: HTTP 8765, bus 7447.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import platformdirs

from stair_grasp.common.bus import DEFAULT_BUS_PORT, BusConfig

APP_NAME = "stair-grasp"
DEFAULT_HTTP_PORT = 8765


def default_data_dir() -> Path:
    """The user's data directory for stair-grasp (STAIR_DATA_DIR overrides it)."""
    return Path(os.environ.get("STAIR_DATA_DIR") or platformdirs.user_data_dir(APP_NAME))


RUNTIME_FILE = "runtime.json"


@dataclass(frozen=True)
class Runtime:
    """What `up` tells clients about the instance it runs."""

    pid: int
    profile: str
    robot: str = "wam1"
    bus_port: int = DEFAULT_BUS_PORT
    http_host: str = "127.0.0.1"
    http_port: int = DEFAULT_HTTP_PORT
    can_port: int | None = None  # the simulator's virtual CAN (socketcand), if simulated
    started: float = field(default_factory=time.time)
    services: list[str] = field(default_factory=list)  # the profile's, in start order
    skipped: list[str] = field(default_factory=list)  # services whose modules are missing

    @property
    def bus_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.bus_port}"

    @property
    def http_url(self) -> str:
        return f"http://{self.http_host}:{self.http_port}"


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (and is not a zombie)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] != "Z"
    except OSError:
        return True


def write(data_dir: Path, runtime: Runtime) -> Path:
    """Write runtime.json atomically."""
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / RUNTIME_FILE
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(asdict(runtime), indent=2) + "\n")
    tmp.replace(path)
    return path


def read(data_dir: Path) -> Runtime | None:
    """The instance's runtime.json, or None when there is none (or it is unreadable)."""
    try:
        data = json.loads((data_dir / RUNTIME_FILE).read_text())
        return Runtime(**data)
    except (OSError, ValueError, TypeError):
        return None


def running(data_dir: Path) -> Runtime | None:
    """The runtime of a live instance using `data_dir`, or None."""
    rt = read(data_dir)
    return rt if rt is not None and pid_alive(rt.pid) else None


def remove(data_dir: Path, pid: int) -> None:
    """Delete runtime.json if it is this pid's."""
    rt = read(data_dir)
    if rt is not None and rt.pid == pid:
        (data_dir / RUNTIME_FILE).unlink(missing_ok=True)


# --- what client commands share ---------------------------------------------------------------


def add_client_args(parser: argparse.ArgumentParser) -> None:
    """--data-dir, --bus-port and --http-port, as every client subcommand takes them."""
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help=f"instance directory (default {default_data_dir()})",
    )
    parser.add_argument("--bus-port", type=int, default=None, help="override the bus port")
    parser.add_argument("--http-port", type=int, default=None, help="override the HTTP port")


def data_dir(args: argparse.Namespace) -> Path:
    return Path(args.data_dir) if getattr(args, "data_dir", None) else default_data_dir()


def client_runtime(args: argparse.Namespace) -> Runtime:
    """The instance a client command talks to: runtime.json, then the flags, then defaults."""
    rt = read(data_dir(args)) or Runtime(pid=0, profile="")
    changes = {}
    if getattr(args, "bus_port", None):
        changes["bus_port"] = args.bus_port
    if getattr(args, "http_port", None):
        changes["http_port"] = args.http_port
    return Runtime(**{**asdict(rt), **changes})


def bus_config(args: argparse.Namespace) -> BusConfig:
    """The BusConfig of the instance a client command talks to."""
    rt = client_runtime(args)
    return BusConfig(robot=rt.robot, endpoint=rt.bus_endpoint)


def http_url(args: argparse.Namespace) -> str:
    """The base URL of the instance's HTTP API."""
    return client_runtime(args).http_url
