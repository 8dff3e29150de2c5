"""Bring-up of the arm: open the bus, wake the pucks, set up the safety module, zero, run the loop.

Start-up follows libbarrett: WAM pucks idle; safety limits set and read back; if the safety module
is not zeroed, IFAULT + SET P (the arm rests at home) + ZERO=1; then the control loop runs and the
arm moves once the safety module is ACTIVE (the operator's Shift-Activate on the pendant).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from stair_grasp.arm_driver.can_link import CanLink, open_bus
from stair_grasp.arm_driver.control import CommandUpdate, ControlLoop
from stair_grasp.arm_driver.devices import (
    Hand,
    PuckInfo,
    SafetyModule,
    Wam,
    find_pucks,
    wake_pucks,
)
from stair_grasp.arm_driver.errors import CanLinkError, DeviceError, StoppedError
from stair_grasp.arm_driver.hand_control import HandController
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.common.robot import params

log = logging.getLogger(__name__)


class ArmDriver:
    """The WAM (and the hand, if present) on one CAN bus."""

    def __init__(
        self,
        settings: ArmDriverSettings,
        gravity: Callable[[np.ndarray], np.ndarray] | None = None,
        on_update: Callable[[CommandUpdate], None] | None = None,
    ) -> None:
        if gravity is None:
            from stair_grasp.common.robot.model import gravity_torques

            gravity = gravity_torques
        self.settings, self.gravity = settings, gravity
        self.on_update = on_update or (lambda _u: None)
        self.link: CanLink | None = None
        self.loop: ControlLoop | None = None
        self.hand: HandController | None = None
        self.limits: dict[str, int] = {}
        self.enumerated: dict[int, int] = {}  # node -> STAT, as found before the wake-up
        self.pucks: dict[int, PuckInfo] = {}  # the awake pucks the driver uses

    def connect(self, stop: threading.Event | None = None) -> ArmDriver:
        """Open the bus and bring the arm up. With `stop`: StoppedError (the bus closed, the WAM
        idle) soon after it is set: opening the bus and the pucks' wake-up watch it, and it is
        looked at between the other steps (each a few tens of ms at most)."""
        s = self.settings
        self.link = link = CanLink(open_bus(s, stop))
        try:
            # the nodes the driver drives get the usual reply time, the rest of the bus a scan
            expected = [*params.WAM_PUCK_IDS, params.SAFETY_MODULE_ID, *params.HAND_PUCK_IDS]
            present = find_pucks(link, expected, s.property_timeout)
            present.update(find_pucks(link, [n for n in range(1, 32) if n not in expected]))
            self.enumerated = present
            log.info("pucks on the bus: %s", sorted(present))
            _check(stop)
            nodes = [*params.WAM_PUCK_IDS, params.SAFETY_MODULE_ID]
            with_hand = s.use_hand and all(n in present for n in params.HAND_PUCK_IDS)
            if with_hand:
                nodes += list(params.HAND_PUCK_IDS)
            self.pucks = infos = wake_pucks(link, nodes, s.wake_time, stop)
            safety = SafetyModule(link, infos[params.SAFETY_MODULE_ID], s.property_timeout)
            wam = Wam(link, infos, s.property_timeout)
            wam.idle()
            _check(stop)
            self.limits = safety.configure(
                (s.torque_warning, s.torque_fault), (s.velocity_warning, s.velocity_fault)
            )
            if not safety.zeroed():
                log.info("arm not zeroed: defining the home pose %s", params.WAM_HOME)
                safety.ignore_next_velocity_fault()
                wam.define_position(params.WAM_HOME)
                safety.mark_zeroed()
            _check(stop)
            hand = Hand(link, infos, s.property_timeout) if with_hand else None
            self.loop = ControlLoop(wam, safety, s, self.gravity, self.on_update, hand)
            self.loop.start()
            if hand is not None:
                self.hand = HandController(hand, self.on_update)
            _check(stop)
        except (CanLinkError, DeviceError, StoppedError):
            self.close()
            raise
        log.info(
            "arm driver up (%s hand); waiting for Shift-Activate", "with" if self.hand else "no"
        )
        return self

    def wait_active(self, timeout: float | None = None) -> bool:
        """Wait until the safety module is ACTIVE and the loop holds the arm."""
        assert self.loop is not None
        limit = timeout if timeout is not None else self.settings.activate_timeout
        return _wait(
            lambda: self.loop is not None and self.loop.state().mode in ("hold", "tracking"),
            limit,
        )

    def hand_positions(self) -> np.ndarray:
        """[F1, F2, F3 proximal, spread] (rad) as the control loop last read them."""
        return np.zeros(4) if self.loop is None else self.loop.state().hand.copy()

    def close(self) -> None:
        if self.hand is not None:
            self.hand.close()
        if self.loop is not None:
            self.loop.stop()
            try:
                self.loop.wam.idle()
            except CanLinkError:
                log.warning("could not idle the WAM on the way out")
        if self.link is not None:
            self.link.close()
        self.link = self.loop = self.hand = None

    def __enter__(self) -> ArmDriver:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check(stop: threading.Event | None) -> None:
    if stop is not None and stop.is_set():
        raise StoppedError("stopped during the arm's bring-up")


def _wait(predicate: Callable[[], bool], timeout: float, period: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()
