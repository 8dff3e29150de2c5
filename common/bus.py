"""Typed Zenoh helpers: one session per service, typed publish/subscribe/query, liveliness, health.

Topology (dependencies.md): one router process listens on a loopback TCP endpoint; every service
opens in client mode and connects to it. A user's own Zenoh JSON5 file replaces the generated
configuration (TLS, a remote router, a real zenohd). Handlers run on worker threads, never on
Zenoh's callback thread; a payload that fails to decode is logged once per key and reason,
counted in health and skipped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from stair_grasp.common.health import HealthCounters
from stair_grasp.schemas import DecodeError, Message, decode_as, encode, keys, peek_schema

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)

DEFAULT_BUS_PORT = 7447
_STOP = object()  # the marker that ends a worker thread


class BusError(Exception):
    """Root of the bus errors."""


class BusTimeoutError(BusError):
    """A request got no valid reply in time."""


@dataclass(frozen=True)
class BusConfig:
    """Where the bus is. `zenoh_config` (a JSON5 file) overrides the generated configuration."""

    robot: str = "wam1"
    endpoint: str = f"tcp/127.0.0.1:{DEFAULT_BUS_PORT}"
    zenoh_config: Path | None = None

    @classmethod
    def from_env(cls) -> BusConfig:
        """Read STAIR_ROBOT, STAIR_BUS_ENDPOINT and STAIR_ZENOH_CONFIG (the launcher sets them)."""
        path = os.environ.get("STAIR_ZENOH_CONFIG")
        return cls(
            robot=os.environ.get("STAIR_ROBOT", cls.robot),
            endpoint=os.environ.get("STAIR_BUS_ENDPOINT", cls.endpoint),
            zenoh_config=Path(path) if path else None,
        )

    def env(self) -> dict[str, str]:
        """The environment that makes a child process's `from_env()` return this config."""
        out = {"STAIR_ROBOT": self.robot, "STAIR_BUS_ENDPOINT": self.endpoint}
        if self.zenoh_config is not None:
            out["STAIR_ZENOH_CONFIG"] = str(self.zenoh_config)
        return out


def zenoh_config(config: BusConfig, *, router: bool = False) -> zenoh.Config:
    """The Zenoh configuration for a client of the router, or for the router itself."""
    if config.zenoh_config is not None and not router:
        return zenoh.Config.from_file(str(config.zenoh_config))
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router" if router else "client"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if router:
        conf.insert_json5("listen/endpoints", json.dumps([config.endpoint]))
    else:
        conf.insert_json5("connect/endpoints", json.dumps([config.endpoint]))
        conf.insert_json5("listen/endpoints", "[]")
    return conf


class _Worker:
    """A bounded queue drained by one daemon thread; when full, the oldest item is dropped."""

    def __init__(
        self, name: str, handle: Callable[[Any], None], size: int, on_drop: Callable[[], None]
    ):
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=size)
        self._handle = handle
        self._on_drop = on_drop
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def push(self, item: Any) -> None:
        while True:
            try:
                self._queue.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self._on_drop()
                except queue.Empty:
                    pass

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            try:
                self._handle(item)
            except Exception:
                log.exception("handler on %s failed", self._thread.name)

    def stop(self) -> None:
        """End the thread: queued items are dropped, the stop marker goes in, then join."""
        while True:
            try:
                self._queue.put_nowait(_STOP)
                break
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    self._queue.get_nowait()
        self._thread.join(timeout=1.0)


class Publisher:
    """Publishes one message type on one key, with its encoding declared."""

    def __init__(self, pub: Any, msg_type: type[Message]) -> None:
        self._pub = pub
        self._type = msg_type

    def put(self, msg: Message) -> None:
        if not isinstance(msg, self._type):
            raise TypeError(f"publisher of {self._type.SCHEMA} given {type(msg).__name__}")
        self._pub.put(encode(msg))


class Bus:
    """A service's session on the bus. Use as a context manager, or call close()."""

    def __init__(self, service: str, config: BusConfig | None = None) -> None:
        self.service = service
        self.config = config or BusConfig.from_env()
        self.health = HealthCounters(service)
        self._session = zenoh.open(zenoh_config(self.config))
        self._closing: list[Callable[[], None]] = []
        token = self._session.liveliness().declare_token(keys.alive(self.config.robot, service))
        self._closing.append(token.undeclare)

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def key(self, topic: str) -> str:
        return keys.key(self.config.robot, topic)

    def _drop_counter(self, key: str) -> Callable[[], None]:
        return lambda: self.health.count(f"dropped/{key}")

    # ------------------------------------------------------------------------- publish/subscribe

    def publisher(self, topic: str, msg_type: type[Message], *, large: bool = False) -> Publisher:
        """A publisher; `large` payloads (clouds, images) block, not drop, under congestion."""
        pub = self._session.declare_publisher(
            self.key(topic),
            encoding=zenoh.Encoding(msg_type.encoding()),
            congestion_control=zenoh.CongestionControl.BLOCK if large else None,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._closing.append(pub.undeclare)
        return Publisher(pub, msg_type)

    def subscribe(
        self,
        topic: str,
        msg_type: type[M],
        handler: Callable[[M], None],
        *,
        queue_size: int = 8,
        latest: bool = False,
    ) -> None:
        """Call `handler(msg)` on a worker thread for each valid message on `topic`.

        When the handler falls behind, the oldest queued message is dropped and counted in health;
        with `latest` (state streams), only the newest message is kept and drops are not counted.
        """
        key = self.key(topic)

        def handle(payload: bytes) -> None:
            try:
                msg = decode_as(payload, msg_type)
            except DecodeError as exc:
                self.health.bad_input(key, peek_schema(payload), str(exc))
                return
            handler(msg)

        worker = _Worker(
            f"sub:{key}", handle, queue_size, lambda: self.health.count(f"dropped/{key}")
        )
        sub = self._session.declare_subscriber(key, lambda s: worker.push(s.payload.to_bytes()))
        self._closing += [worker.stop, sub.undeclare]

    # ------------------------------------------------------------------------------ query/reply

    def serve(
        self,
        topic: str,
        request_type: type[M],
        handler: Callable[[M], Message],
        *,
        queue_size: int = 4,
    ) -> None:
        """Answer requests on `topic` with `handler(request)`'s message, on a worker thread."""
        key = self.key(topic)

        def handle(query: Any) -> None:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    request = decode_as(payload, request_type)
                except DecodeError as exc:
                    self.health.bad_input(key, peek_schema(payload), str(exc))
                    query.reply_err(f"bad request: {exc}".encode())
                    return
                reply = handler(request)
                query.reply(key, encode(reply), encoding=zenoh.Encoding(reply.encoding()))
            finally:
                query.drop()

        worker = _Worker(
            f"srv:{key}", handle, queue_size, lambda: self.health.count(f"dropped/{key}")
        )
        queryable = self._session.declare_queryable(key, worker.push)
        self._closing += [worker.stop, queryable.undeclare]

    def request(self, topic: str, msg: Message, reply_type: type[R], timeout: float = 5.0) -> R:
        """Send `msg` to the queryable on `topic` and return its typed reply."""
        key = self.key(topic)
        replies = self._session.get(
            key,
            payload=encode(msg),
            encoding=zenoh.Encoding(msg.encoding()),
            timeout=timeout,
        )
        errors = []
        for reply in replies:
            if reply.ok is not None:
                try:
                    return decode_as(reply.ok.payload.to_bytes(), reply_type)
                except DecodeError as exc:
                    errors.append(str(exc))
            elif reply.err is not None:
                errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
        if errors:
            raise BusError(f"{key}: {'; '.join(errors)}")
        raise BusTimeoutError(f"no reply on {key} within {timeout:.1f} s (is its service running?)")

    # ------------------------------------------------------------------------------ presence

    def alive(self, timeout: float = 1.0) -> set[str]:
        """The services whose liveliness tokens are on the bus now."""
        prefix = keys.key(self.config.robot, "alive") + "/"
        replies = self._session.liveliness().get(keys.alive(self.config.robot), timeout=timeout)
        return {str(r.ok.key_expr).removeprefix(prefix) for r in replies if r.ok is not None}

    def wait_for(self, services: set[str], timeout: float) -> set[str]:
        """Wait until all `services` are alive; return those still missing at the timeout."""
        deadline = time.monotonic() + timeout
        missing = set(services)
        while missing and time.monotonic() < deadline:
            missing -= self.alive(timeout=0.5)
            if missing:
                time.sleep(0.05)
        return missing

    def publish_health(self, period: float = 1.0) -> None:
        """Publish this service's Health every `period` seconds until the bus closes."""
        from stair_grasp.schemas import Health

        pub = self.publisher(keys.health(self.service), Health)
        stop = threading.Event()

        def loop() -> None:
            while not stop.wait(period):
                pub.put(self.health.snapshot())

        thread = threading.Thread(target=loop, name=f"health:{self.service}", daemon=True)
        thread.start()
        self._closing.append(stop.set)  # undone first: the loop stops before its publisher

    def close(self) -> None:
        """Undeclare everything (liveliness last) and close the session."""
        for undo in reversed(self._closing):
            try:
                undo()
            except Exception:  # closing must go on whatever one part says
                log.debug("while closing the bus", exc_info=True)
        self._closing.clear()
        self._session.close()  # type: ignore[no-untyped-call]
