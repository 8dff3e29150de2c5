"""The API service: HTTP (uvicorn) in the main thread, the executive and the bus behind it."""

from __future__ import annotations

import argparse
import gc
import logging
from dataclasses import replace
from pathlib import Path

import uvicorn
import zenoh

from stair_grasp.api.app import build_app
from stair_grasp.api.auth import load_or_create_token
from stair_grasp.api.deps import ApiParts
from stair_grasp.api.errors import ApiError
from stair_grasp.api.events import JobEvents
from stair_grasp.api.executive import Executive
from stair_grasp.api.presence import Presence
from stair_grasp.api.settings import ApiSettings
from stair_grasp.api.store import JobStore
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.process import configure_service_logging, on_stop_signals

log = logging.getLogger(__name__)
SERVICE = "api"


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m stair_grasp.api", description=__doc__)
    parser.add_argument("--host", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="HTTP port (default 8765)")
    parser.add_argument("--data-dir", type=Path, help="database and token directory")
    return parser.parse_args(argv)


def settings_from(args: argparse.Namespace) -> ApiSettings:
    """The environment's settings with the command line's overrides."""
    settings = ApiSettings.from_env()
    overrides = {k: v for k, v in vars(args).items() if v is not None}
    return replace(settings, **overrides) if overrides else settings


def serve(settings: ApiSettings, bus_config: BusConfig | None = None) -> int:
    """Run the API until SIGINT/SIGTERM; 0 on a clean stop."""
    token = load_or_create_token(settings.token_file, settings.token)
    store = JobStore(settings.database)
    for job in store.recover():
        log.warning("job %s: %s", job.id, job.reason)
    try:
        bus = Bus(SERVICE, bus_config)
    except zenoh.ZError as exc:
        raise ApiError(f"cannot reach the bus ({exc}); is the router running?") from None
    presence = Presence(bus, watched=settings.required_services)
    events = JobEvents()
    executive = Executive(bus, store, events, presence, settings.executive)
    parts = ApiParts(store, executive, events, presence, token, settings.required_services)
    server = uvicorn.Server(
        uvicorn.Config(
            build_app(parts),
            host=settings.host,
            port=settings.port,
            log_level="info",
            access_log=settings.access_log,
        )
    )

    def stop() -> None:
        server.should_exit = True

    on_stop_signals(stop)  # uvicorn takes these over while serving, then hands back
    try:
        executive.start()
        bus.health.state = "ok"
        bus.publish_health()
        log.info(
            "HTTP API on http://%s:%d (jobs in %s)", settings.host, settings.port, settings.database
        )
        # The start-up's objects (modules, the app, the bus) live as long as the process: kept
        # out of the collector's scans, a full collection no longer stalls every request in
        # flight for about 100 ms.
        gc.freeze()
        server.run()
        return 0 if server.started else 1
    except SystemExit as exc:  # uvicorn exits this way when it cannot bind
        return int(exc.code or 1)
    finally:
        executive.close()
        presence.close()
        bus.close()
        store.close()


def main(argv: list[str] | None = None) -> int:
    """`python -m stair_grasp.api [--host H] [--port N] [--data-dir DIR]`."""
    configure_service_logging()
    try:
        return serve(settings_from(_parse(argv)))
    except ApiError as exc:
        log.error("%s", exc)
        return 2
