"""The Zenoh router process the launcher starts first: every service connects to it as a client.

`router_in_thread` runs one inside a process instead (tests, tools), on a free port by default.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import zenoh

from stair_grasp.common.bus import BusConfig, zenoh_config
from stair_grasp.common.process import configure_service_logging, stop_event_on_signals

log = logging.getLogger(__name__)

READY_TIMEOUT = 10.0  # s for a router thread to listen


def run_router(
    config: BusConfig,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
) -> None:
    """Serve the bus on `config.endpoint` until SIGTERM/SIGINT (or `stop` is set); `ready` is set
    once it listens."""
    stop = stop_event_on_signals(stop)
    session = zenoh.open(zenoh_config(config, router=True))
    log.info("router listening on %s", config.endpoint)
    if ready is not None:
        ready.set()
    try:
        stop.wait()
    finally:
        session.close()  # type: ignore[no-untyped-call]
        log.info("router stopped")


def free_loopback_endpoint() -> str:
    """A `tcp/127.0.0.1:<port>` endpoint that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@contextmanager
def router_in_thread(config: BusConfig | None = None) -> Iterator[BusConfig]:
    """A router in a daemon thread, listening, until the block ends; on `config`, or else on a
    free loopback port (robot wam1). Yields the config that reaches it."""
    config = config or BusConfig(robot="wam1", endpoint=free_loopback_endpoint())
    stop, ready = threading.Event(), threading.Event()
    failed: list[zenoh.ZError] = []

    def serve() -> None:
        try:
            run_router(config, stop, ready)
        except zenoh.ZError as exc:  # the endpoint is taken or cannot be listened on
            failed.append(exc)

    thread = threading.Thread(target=serve, name="router", daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + READY_TIMEOUT
        while not ready.wait(0.02):
            if not thread.is_alive() or time.monotonic() > deadline:
                why = f": {failed[0]}" if failed else ""
                raise RuntimeError(f"the router on {config.endpoint} did not start{why}")
        yield config
    finally:
        stop.set()
        thread.join(timeout=2.0)


def main(argv: list[str] | None = None) -> int:
    """`python -m stair_grasp.deploy.router [--endpoint tcp/127.0.0.1:7447]`."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--endpoint", default=BusConfig.from_env().endpoint)
    args = parser.parse_args(argv)
    configure_service_logging()
    run_router(BusConfig(endpoint=args.endpoint))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
