"""`python -m stair_grasp.arm_driver`: run the arm driver until SIGINT/SIGTERM."""

from __future__ import annotations

import logging
import signal
import threading

from stair_grasp.arm_driver.service import ArmService
from stair_grasp.arm_driver.settings import ArmDriverSettings


def main() -> int:
    """Read the settings from the environment, serve the arm on the bus, stop on a signal."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    service = ArmService(ArmDriverSettings.from_env())
    try:
        service.run(stop)
    finally:
        service.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
