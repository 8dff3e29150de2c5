"""What every service process does: log in one format, and stop cleanly on SIGINT/SIGTERM
through one threading.Event."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
SERVICE_LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"


def configure_service_logging(level: int | str = logging.INFO) -> None:
    """A service process logs on stderr: time, logger, level (a name or number), message."""
    logging.basicConfig(
        level=level.upper() if isinstance(level, str) else level, format=SERVICE_LOG_FORMAT
    )


def on_stop_signals(handler: Callable[[], None]) -> bool:
    """Call `handler` on SIGINT and SIGTERM; True once installed. Python lets only the main
    thread install signal handlers: elsewhere (a service run in a test's thread) this is False."""
    if threading.current_thread() is not threading.main_thread():
        return False
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: handler())
    return True


def stop_event_on_signals(
    stop: threading.Event | None = None, on_repeat: Callable[[], None] | None = None
) -> threading.Event:
    """`stop` (a new Event by default), set on SIGINT/SIGTERM; `on_repeat` is called on a signal
    that comes once `stop` is set (a second Ctrl-C: hurry)."""
    event = threading.Event() if stop is None else stop

    def handle() -> None:
        if event.is_set() and on_repeat is not None:
            on_repeat()
        event.set()

    on_stop_signals(handle)
    return event
