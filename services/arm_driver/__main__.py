"""`python -m stair_grasp.arm_driver`: run the arm driver until SIGINT/SIGTERM."""

from __future__ import annotations

import logging
import sys

from stair_grasp.arm_driver.service import ArmService
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.common.process import stop_event_on_signals

#: GIL switch interval of the driver's process: a thread that wakes for its control cycle waits
#: at most this long for another busy thread (Python's default, 5 ms, is 2.5 control periods).
SWITCH_INTERVAL = 0.0005


def main() -> int:
    """Read the settings from the environment, serve the arm on the bus, stop on a signal."""
    sys.setswitchinterval(SWITCH_INTERVAL)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = stop_event_on_signals()
    service = ArmService(ArmDriverSettings.from_env())
    try:
        service.run(stop)
    finally:
        service.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
