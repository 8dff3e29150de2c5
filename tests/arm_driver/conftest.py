"""Fixtures of the arm driver tests (helpers in arm_fakes.py)."""

from __future__ import annotations

import sys
from collections.abc import Iterator

import numpy as np
import pytest
from arm_fakes import SimBus, running_sim

from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL


@pytest.fixture(autouse=True)
def fast_thread_switching() -> Iterator[None]:
    """The driver's process runs with a 0.5 ms GIL switch interval (main() sets it); so do tests
    that put the pucks, the server, the physics and the loop in one process."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    yield
    sys.setswitchinterval(before)


@pytest.fixture
def sim_bus() -> Iterator[SimBus]:
    with running_sim(np.array([0.0, -1.0, 0.0, 2.0, 0.0, 0.5, 0.0])) as sim:
        yield sim
