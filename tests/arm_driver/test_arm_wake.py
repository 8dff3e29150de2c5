"""Waking the pucks: one that answers late is asked once more; one that never answers is named."""

from __future__ import annotations

import pytest

from stair_grasp.arm_driver import devices
from stair_grasp.arm_driver.errors import CanLinkError, DeviceError
from stair_grasp.common import barrett as bt


class SlowLink:
    """A link whose pucks are awake; node `late` answers STAT only when given `late_after` s."""

    def __init__(self, late: int, late_after: float) -> None:
        self.late, self.late_after = late, late_after
        self.asked: list[tuple[int, float]] = []

    def get_property(self, node: int, prop: int, timeout: float) -> int:
        if prop == 5:
            self.asked.append((node, timeout))
            if node == self.late and timeout < self.late_after:
                raise CanLinkError(f"puck {node} did not answer GET 5")
            return int(bt.Status.READY)
        return {0: 200, 1: int(bt.Role.MOTOR)}[prop]

    def try_get_property(self, node: int, prop: int, timeout: float) -> int | None:
        try:
            return self.get_property(node, prop, timeout)
        except CanLinkError:
            return None

    def set_property(self, node: int, prop: int, value: int) -> None:
        raise AssertionError("awake pucks need no SET STAT")


def test_a_puck_that_answers_late_is_asked_once_more_and_woken() -> None:
    link = SlowLink(late=3, late_after=0.1)
    infos = devices.wake_pucks(link, [1, 2, 3], wake_time=0.0)  # type: ignore[arg-type]
    assert sorted(infos) == [1, 2, 3]
    stat_asks = [timeout for node, timeout in link.asked if node == 3]
    assert stat_asks == [devices.STAT_TIMEOUT, devices.STAT_RETRY_TIMEOUT]
    assert [node for node, _ in link.asked].count(1) == 1  # the prompt ones are asked once


def test_a_puck_that_never_answers_is_named() -> None:
    link = SlowLink(late=2, late_after=10.0)
    with pytest.raises(DeviceError, match=r"no answer from pucks \[2\]"):
        devices.wake_pucks(link, [1, 2, 3], wake_time=0.0)  # type: ignore[arg-type]
