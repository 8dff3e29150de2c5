"""The Zenoh router process the launcher starts first: every service connects to it as a client."""

from __future__ import annotations

import logging
import threading

import zenoh

from stair_grasp.common.bus import BusConfig, zenoh_config
from stair_grasp.common.process import stop_event_on_signals

log = logging.getLogger(__name__)


def run_router(config: BusConfig, stop: threading.Event | None = None) -> None:
    """Serve the bus on `config.endpoint` until SIGTERM/SIGINT (or `stop` is set)."""
    stop = stop_event_on_signals(stop)
    session = zenoh.open(zenoh_config(config, router=True))
    log.info("router listening on %s", config.endpoint)
    try:
        stop.wait()
    finally:
        session.close()  # type: ignore[no-untyped-call]
        log.info("router stopped")


def main(argv: list[str] | None = None) -> int:
    """`python -m stair_grasp.deploy.router [--endpoint tcp/127.0.0.1:7447]`."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--endpoint", default=BusConfig.from_env().endpoint)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    run_router(BusConfig(endpoint=args.endpoint))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
