"""A time-critical thread's scheduling setting: parsed and checked, applied or refused."""

from __future__ import annotations

import os
import threading

import pytest

from stair_grasp.arm_driver.errors import SettingsError
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.common import scheduling
from stair_grasp.simulator.errors import SimulatorError
from stair_grasp.simulator.service import SimSettings


def test_specs_parse_and_bad_ones_are_settings_errors() -> None:
    assert scheduling.parse("") is None
    assert scheduling.parse("fifo:10") == ("fifo", 10)
    assert scheduling.parse("nice:-5") == ("nice", -5)
    for bad in ("rr:10", "fifo:0", "fifo:100", "nice:-21", "nice:x", "fifo"):
        with pytest.raises(ValueError, match="scheduling"):
            scheduling.parse(bad)
    with pytest.raises(SettingsError, match="control_scheduling"):
        ArmDriverSettings(control_scheduling="fifo:200")
    with pytest.raises(SimulatorError, match="can_scheduling"):
        SimSettings(can_scheduling="rr:1")
    assert ArmDriverSettings.from_env(
        {"STAIR_ARM_CONTROL_SCHEDULING": "nice:-3"}
    ).control_scheduling


def test_a_nice_value_is_given_to_the_calling_thread_only() -> None:
    got: list[int] = []

    def worker() -> None:
        here = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        assert scheduling.apply_to_this_thread(f"nice:{here + 1}")  # lowering is always allowed
        got.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) - here)

    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    assert got == [1]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before


def test_a_refused_request_leaves_the_thread_as_it_is(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def refuse(*_args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert not scheduling.apply_to_this_thread("fifo:10")
    assert "keeps its scheduling" in caplog.text
