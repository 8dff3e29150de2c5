"""The Zenoh router process the launcher starts first: every service connects to it as a client."""

from __future__ import annotations

import logging
import signal
import threading

import zenoh

from stair_grasp.common.bus import BusConfig, zenoh_config

log = logging.getLogger(__name__)


def run_router(config: BusConfig, stop: threading.Event | None = None) -> None:
    """Serve the bus on `config.endpoint` until SIGTERM/SIGINT (or `stop` is set)."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(zenoh_config(config, router=True))
    log.info("router listening on %s", config.endpoint)
    try:
        stop.wait()
    finally:
        session.close()  # type: ignore[no-untyped-call]
        log.info("router stopped")
