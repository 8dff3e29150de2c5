"""`stair-grasp up`: the router, then each service of a TOML profile, as local processes.

Each child runs `python -m <module>` in its own process group (so Ctrl-C reaches only the
launcher, which then stops everything in reverse order, router last, and sweeps each group) and
dies with the launcher (PR_SET_PDEATHSIG). Every output line is prefixed with the service's
name and appended to <data-dir>/logs/<service>.log. A service that dies is restarted with
backoff up to its `restarts` limit; past it, `up` stops everything and says which one failed.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from stair_grasp.common import runtime
from stair_grasp.common.barrett import SOCKETCAND_PORT
from stair_grasp.common.bus import BusConfig
from stair_grasp.deploy import watch
from stair_grasp.schemas import keys

PROFILES = Path(__file__).parent / "profiles"
ROUTER_MODULE = "stair_grasp.deploy.cli"
STOP_GRACE = 8.0
BACKOFF_MAX = 10.0
STABLE_AFTER = 60.0  # a service that ran this long before dying starts its restart count afresh
PR_SET_PDEATHSIG = 1


class LaunchError(Exception):
    """The system cannot be started (bad profile, port taken, required service missing)."""


@dataclass(frozen=True)
class ServiceSpec:
    """One service of a profile (keys documented in profiles/sim.toml)."""

    name: str
    module: str
    args: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)
    wait_alive: bool = False
    alive_timeout: float = 30.0
    required: bool = False
    restarts: int = 3


@dataclass(frozen=True)
class Profile:
    name: str
    robot: str
    services: tuple[ServiceSpec, ...]


def load_profile(name: str) -> Profile:
    """A profile by name (sim, robot) or by path to a TOML file."""
    path = Path(name) if name.endswith(".toml") else PROFILES / f"{name}.toml"
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        known = ", ".join(sorted(p.stem for p in PROFILES.glob("*.toml")))
        raise LaunchError(f"no profile {name!r} (known: {known}, or a path to a .toml)") from None
    except tomllib.TOMLDecodeError as exc:
        raise LaunchError(f"profile {path}: {exc}") from None
    services = []
    for svc, table in data.get("services", {}).items():
        try:
            table = dict(table)
            table["args"] = tuple(str(a) for a in table.get("args", ()))
            table["env"] = {str(k): str(v) for k, v in table.get("env", {}).items()}
            services.append(ServiceSpec(name=svc, **table))
        except TypeError as exc:
            raise LaunchError(f"profile {path}, service {svc}: {exc}") from None
    return Profile(name=path.stem, robot=str(data.get("robot", "wam1")), services=tuple(services))


@dataclass(frozen=True)
class LaunchOptions:
    profile: Profile
    data_dir: Path
    bus_port: int
    http_port: int
    http_host: str = "127.0.0.1"


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class Child:
    """One service process: started, watched, restarted, stopped with its whole group."""

    def __init__(self, spec: ServiceSpec, out: Output, log_dir: Path) -> None:
        self.spec = spec
        self.proc: subprocess.Popen[bytes] | None = None
        self.deaths = 0
        self.restart_at: float | None = None
        self.started_at = 0.0
        self._out = out
        self._log_path = log_dir / f"{spec.name}.log"
        self._reader: threading.Thread | None = None

    def start(self, env: dict[str, str]) -> None:
        cmd = [sys.executable, "-m", self.spec.module, *self.spec.args]
        self.proc = subprocess.Popen(
            cmd,
            env={**env, **self.spec.env},
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        self.restart_at = None
        self.started_at = time.monotonic()
        self._reader = threading.Thread(target=self._pump, args=(self.proc.stdout,), daemon=True)
        self._reader.start()

    def _pump(self, stream: IO[bytes]) -> None:
        with open(self._log_path, "ab") as log:
            for raw in stream:
                log.write(raw)
                log.flush()
                self._out.line(self.spec.name, raw.decode(errors="replace").rstrip("\n"))

    def exited(self) -> int | None:
        """The exit code if the process has ended, else None."""
        return None if self.proc is None else self.proc.poll()

    def stop(self, hurry: threading.Event, grace: float = STOP_GRACE) -> None:
        """SIGTERM the group, SIGKILL what is left after `grace` (or once `hurry`), then reap."""
        if self.proc is None:
            return
        pgid = self.proc.pid  # its own session: the group id is its pid
        if self.proc.poll() is None:
            _signal_group(pgid, signal.SIGTERM)
            deadline = time.monotonic() + grace
            while self.proc.poll() is None and not hurry.is_set():
                if time.monotonic() > deadline:
                    self._out.line(
                        "up", f"{self.spec.name} did not stop in {grace:.0f} s: killing it"
                    )
                    break
                time.sleep(0.02)
        _signal_group(pgid, signal.SIGKILL)  # also whatever it left behind in its group
        self.proc.wait()
        if self._reader is not None:
            self._reader.join(timeout=2.0)


def _signal_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


class Output:
    """Prefixed lines on one stream, from many threads."""

    def __init__(self, stream: IO[str]) -> None:
        self._stream = stream
        self._lock = threading.Lock()
        self.width = 13

    def line(self, name: str, text: str) -> None:
        with self._lock, contextlib.suppress(OSError, ValueError):  # a closed terminal or pipe
            self._stream.write(f"{name:>{self.width}} | {text}\n")
            self._stream.flush()


def port_free(port: int) -> bool:
    """Whether a server could listen on the loopback port now. Connections of a stopped
    instance that linger in TIME_WAIT do not count: the router and uvicorn listen with
    SO_REUSEADDR, and so does this test."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def module_present(module: str) -> bool:
    """Whether `python -m module` can run (the package and its __main__ exist)."""
    try:
        return importlib.util.find_spec(f"{module}.__main__") is not None
    except ImportError:
        return False


class Launcher:
    """Starts, supervises and stops one instance; `run(stop)` returns the exit code."""

    def __init__(self, options: LaunchOptions, stream: IO[str] = sys.stdout) -> None:
        self.options = options
        self.out = Output(stream)
        self.bus = BusConfig(
            robot=options.profile.robot, endpoint=f"tcp/127.0.0.1:{options.bus_port}"
        )
        self.children: list[Child] = []
        self.skipped: list[str] = []
        self.failed: str | None = None
        self.hurry = threading.Event()  # a second Ctrl-C: kill what is still stopping
        self.can_port = self._pick_can_port()
        self._session: Any = None

    def _pick_can_port(self) -> int | None:
        """The simulator's virtual CAN (socketcand) port: the default if free, else a free one,
        so two simulated instances never collide; None without a simulator in the profile."""
        if "simulator" not in {s.name for s in self.options.profile.services}:
            return None
        if "STAIR_SIM_CAN_PORT" in os.environ:
            return int(os.environ["STAIR_SIM_CAN_PORT"])
        if port_free(SOCKETCAND_PORT):
            return SOCKETCAND_PORT
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    def say(self, text: str) -> None:
        self.out.line("up", text)

    def _env(self) -> dict[str, str]:
        o = self.options
        needed = [s.name for s in o.profile.services if s.name in keys.SERVICES and s.name != "api"]
        can = (
            {}
            if self.can_port is None
            else {
                "STAIR_SIM_CAN_PORT": str(self.can_port),
                "STAIR_ARM_CAN_PORT": str(self.can_port),
            }
        )
        return {
            **can,
            **os.environ,
            **self.bus.env(),
            "PYTHONUNBUFFERED": "1",
            "STAIR_DATA_DIR": str(o.data_dir),
            "STAIR_API_HOST": o.http_host,
            "STAIR_API_PORT": str(o.http_port),
            "STAIR_API_REQUIRED_SERVICES": ",".join(needed),
        }

    def _check(self) -> list[ServiceSpec]:
        o = self.options
        other = runtime.running(o.data_dir)
        if other is not None and other.pid != os.getpid():
            raise LaunchError(
                f"an instance already runs with data dir {o.data_dir} (pid {other.pid}): "
                "stop it, or give this one its own --data-dir"
            )
        for what, port in (("bus", o.bus_port), ("HTTP", o.http_port)):
            if not port_free(port):
                flag = "--bus-port" if what == "bus" else "--http-port"
                raise LaunchError(f"{what} port {port} is in use: pick another with {flag}")
        specs = []
        for spec in o.profile.services:
            if module_present(spec.module):
                specs.append(spec)
            elif spec.required:
                raise LaunchError(f"{spec.name}: module {spec.module} is not installed")
            else:
                self.skipped.append(spec.name)
                self.say(
                    f"SKIPPED {spec.name}: module {spec.module} is not installed "
                    f"(jobs that need it abort with 'no {spec.name} on the bus')"
                )
        return specs

    def run(self, stop: threading.Event) -> int:
        o = self.options
        try:
            specs = self._check()
            (o.data_dir / "logs").mkdir(parents=True, exist_ok=True)
            self.out.width = max([13, *(len(s.name) for s in specs)])
            self._start_router(stop)
            runtime.write(
                o.data_dir,
                runtime.Runtime(
                    pid=os.getpid(),
                    profile=o.profile.name,
                    robot=o.profile.robot,
                    bus_port=o.bus_port,
                    http_host=o.http_host,
                    http_port=o.http_port,
                    can_port=self.can_port,
                    services=[s.name for s in o.profile.services],
                    skipped=self.skipped,
                ),
            )
            try:
                self._session = watch.open_session(self.bus)
            except Exception as exc:  # zenoh raises its own ZError
                raise LaunchError(f"cannot join the bus at {self.bus.endpoint}: {exc}") from None
            for spec in specs:
                if stop.is_set() or self.failed:
                    break
                self._start_service(spec, stop)
            if not stop.is_set() and not self.failed:
                self.say(
                    f"running ({o.profile.name}); HTTP API on http://{o.http_host}:"
                    f"{o.http_port}, bus on {self.bus.endpoint}; Ctrl-C stops everything"
                )
            while not stop.is_set() and not self.failed:
                self._tend()
                stop.wait(0.1)
        except LaunchError as exc:
            self.say(f"cannot start: {exc}")
            self.failed = self.failed or str(exc)
        finally:
            self._stop_all()
            runtime.remove(o.data_dir, os.getpid())
        if self.failed:
            self.say(f"FAILED: {self.failed}")
            return 1
        return 0

    def _start_router(self, stop: threading.Event) -> None:
        spec = ServiceSpec(name="router", module=ROUTER_MODULE, args=("router",), restarts=0)
        child = Child(spec, self.out, self.options.data_dir / "logs")
        child.start(self._env())
        self.children.append(child)
        deadline = time.monotonic() + 10.0
        while not _listening(self.options.bus_port):
            if child.exited() is not None:
                raise LaunchError(f"the router exited with code {child.exited()}")
            if stop.is_set() or time.monotonic() > deadline:
                raise LaunchError("the router did not listen within 10 s")
            time.sleep(0.05)

    def _start_service(self, spec: ServiceSpec, stop: threading.Event) -> None:
        child = Child(spec, self.out, self.options.data_dir / "logs")
        child.start(self._env())
        self.children.append(child)
        if not spec.wait_alive:
            return
        deadline = time.monotonic() + spec.alive_timeout
        while spec.name not in watch.alive(self._session, self.bus.robot, timeout=0.5):
            self._tend()
            if self.failed or stop.is_set():
                return
            if time.monotonic() > deadline:
                raise LaunchError(
                    f"{spec.name} did not appear on the bus within "
                    f"{spec.alive_timeout:.0f} s (see its lines above)"
                )
            time.sleep(0.1)
        self.say(f"{spec.name} is on the bus")

    def _tend(self) -> None:
        """Restart children that died (with backoff); past a child's limit, fail the whole up."""
        now = time.monotonic()
        for child in self.children:
            if child.restart_at is not None:
                if now >= child.restart_at:
                    self.say(f"restarting {child.spec.name}")
                    child.start(self._env())
                continue
            code = child.exited()
            if code is None:
                continue
            if now - child.started_at > STABLE_AFTER:
                child.deaths = 0
            child.deaths += 1
            name = child.spec.name
            if child.deaths > child.spec.restarts:
                self.failed = f"{name} exited with code {code}, {child.deaths} time(s); gave up"
                return
            delay = min(BACKOFF_MAX, 2.0 ** (child.deaths - 1))
            self.say(
                f"{name} exited with code {code}; restart {child.deaths} of "
                f"{child.spec.restarts} in {delay:.0f} s"
            )
            child.restart_at = now + delay

    def _stop_all(self) -> None:
        if self._session is not None:
            with contextlib.suppress(Exception):
                self._session.close()
            self._session = None
        for child in reversed(self.children):
            if child.proc is not None and child.proc.poll() is None:
                self.say(f"stopping {child.spec.name}")
            child.stop(self.hurry)
        self.children.clear()
