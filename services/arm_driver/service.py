"""The arm driver on the bus: ArmState at `state_rate`, trajectory and hand requests with progress,
completion and cancel, e-stop, the commander's heartbeat, health (keys in DEVELOPERS.md)."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.errors import ArmDriverError, StoppedError
from stair_grasp.arm_driver.hand_control import HandRequest
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.health import HealthCounters
from stair_grasp.common.robot import params
from stair_grasp.schemas import (
    ArmState,
    Cancel,
    CommandStatus,
    EStop,
    HandCommand,
    Heartbeat,
    JointTrajectory,
    keys,
)

log = logging.getLogger(__name__)

SERVICE = "arm_driver"
RECONNECT_PERIOD = 1.0
RECONNECT_MAX = 2.0
RECONNECT_AFTER = 2.0
#: A trajectory slowed by more than this factor is accepted with a note saying so (below it,
#: the note would read "1.00x slower").
NOTED_SLOWDOWN = 1.005


class ArmService:
    """Connects the driver to the bus; `run(stop)` serves until `stop` is set."""

    def __init__(
        self,
        settings: ArmDriverSettings,
        bus_config: BusConfig | None = None,
        gravity: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.settings = settings
        self.bus = Bus(SERVICE, bus_config)
        self.driver = ArmDriver(settings, gravity=gravity, on_update=self._on_update)
        self._updates: queue.Queue[CommandUpdate] = queue.Queue()
        self._counted: dict[str, int] = {}
        self._state_pub = self.bus.publisher(keys.ARM_STATE, ArmState)
        self._status_pub = self.bus.publisher(keys.ARM_STATUS, CommandStatus)
        self.bus.serve(keys.ARM_TRAJECTORY, JointTrajectory, self._on_trajectory)
        self.bus.serve(keys.ARM_HAND, HandCommand, self._on_hand)
        self.bus.subscribe(keys.ARM_CANCEL, Cancel, self._on_cancel)
        self.bus.subscribe(keys.ARM_ESTOP, EStop, self._on_estop)
        self.bus.subscribe(keys.EXECUTIVE_HEARTBEAT, Heartbeat, self._on_heartbeat)
        self.bus.publish_health()

    # --- requests ------------------------------------------------------------------------------

    def _status(self, command_id: str, state: str, reason: str = "") -> CommandStatus:
        return CommandStatus(id=command_id, stamp=time.time(), state=state, reason=reason)

    def _on_trajectory(self, msg: JointTrajectory) -> CommandStatus:
        loop = self.driver.loop
        if loop is None:
            return self._status(msg.id, "refused", "the arm driver is not connected to the arm")
        try:
            vmax, amax = params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
            trajectory = plan(msg.times, msg.positions, vmax, amax)
            loop.run_trajectory(msg.id, trajectory)
        except ArmDriverError as exc:
            self.bus.health.count("trajectories_refused")
            return self._status(msg.id, "refused", str(exc))
        self.bus.health.count("trajectories_accepted")
        note = ""
        if trajectory.scale > NOTED_SLOWDOWN:
            note = (
                f"runs {trajectory.duration:.2f} s, {trajectory.scale:.2f}x slower than asked, "
                "to stay within the velocity and acceleration limits"
            )
        return self._status(msg.id, "accepted", note)

    def _on_hand(self, msg: HandCommand) -> CommandStatus:
        hand = self.driver.hand
        if hand is None:
            return self._status(msg.id, "refused", "no BarrettHand on the bus")
        fingers = None if msg.fingers is None else np.asarray(msg.fingers, dtype=float)
        try:
            hand.submit(HandRequest(msg.id, msg.action, msg.spread, fingers))
        except ArmDriverError as exc:
            return self._status(msg.id, "refused", str(exc))
        return self._status(msg.id, "accepted")

    def _on_cancel(self, msg: Cancel) -> None:
        reason = msg.reason or "canceled"
        if self.driver.loop is not None:
            self.driver.loop.cancel(msg.id, reason)
        if self.driver.hand is not None:
            self.driver.hand.cancel(msg.id, reason)

    def _on_estop(self, msg: EStop) -> None:
        log.warning("e-stop from %s: %s", msg.source, msg.reason)
        self.bus.health.count("estops")
        if self.driver.loop is not None:
            self.driver.loop.estop(f"{msg.source}: {msg.reason}")
        if self.driver.hand is not None:
            self.driver.hand.submit(HandRequest(f"estop-{msg.stamp}", "stop"))

    def _on_heartbeat(self, _msg: Heartbeat) -> None:
        if self.driver.loop is not None:
            self.driver.loop.heartbeat()

    def _on_update(self, update: CommandUpdate) -> None:
        self._updates.put(update)  # from the control thread: publish elsewhere

    # --- serving -------------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        """Connect (retrying while the arm or simulator is not there), publish until stop;
        reconnect when the CAN link has been gone for RECONNECT_AFTER seconds."""
        threading.Thread(
            target=self._publish_updates, args=(stop,), name="arm-status", daemon=True
        ).start()
        while self._connect(stop):
            self._serve(stop)
            if stop.is_set():
                return
            log.warning("no CAN replies for %.0f s: reconnecting", RECONNECT_AFTER)
            self.driver.close()
            self._counted.clear()  # the new link and loop count from zero

    def _connect(self, stop: threading.Event) -> bool:
        """Bring the arm up, retrying every RECONNECT_PERIOD, then RECONNECT_MAX seconds (one
        log line per attempt); False once `stop` is set."""
        health = self.bus.health
        attempt, last = 0, ""
        while not stop.is_set():
            attempt += 1
            try:
                self.driver.connect(stop)
                return True
            except StoppedError:
                break
            except ArmDriverError as exc:
                health.state, health.detail = "degraded", f"cannot reach the arm: {exc}"
                wait = RECONNECT_PERIOD if attempt == 1 else RECONNECT_MAX
                level = logging.WARNING if str(exc) != last else logging.INFO
                log.log(
                    level,
                    "cannot reach the arm (attempt %d: %s); again in %.0f s",
                    attempt,
                    exc,
                    wait,
                )
                last = str(exc)
                stop.wait(wait)
        return False

    def _serve(self, stop: threading.Event) -> None:
        period = 1.0 / self.settings.state_rate
        next_t = time.monotonic()
        lost_since: float | None = None
        while not stop.is_set():
            mode = self._publish_state()
            now = time.monotonic()
            lost_since = (lost_since or now) if mode == "disconnected" else None
            if lost_since is not None and now - lost_since > RECONNECT_AFTER:
                return
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))

    def _publish_state(self) -> str:
        """Publish one ArmState and set health from it; returns the arm's mode."""
        loop = self.driver.loop
        if loop is None:
            return "disconnected"
        s = loop.state()
        self._state_pub.put(
            ArmState(
                stamp=s.stamp,
                seq=s.seq,
                positions=s.positions,
                velocities=s.velocities,
                torques=s.torques,
                hand=self.driver.hand_positions(),
                mode=s.mode,
                faults=list(s.faults),
                active_command=s.active_command,
            )
        )
        counters = self.bus.health
        self._count_events(counters)
        active = s.mode in ("hold", "tracking")
        counters.state = "ok" if active else "degraded"
        counters.detail = (
            "" if active else f"arm {s.mode}" + (f": {', '.join(s.faults)}" if s.faults else "")
        )
        return s.mode

    def _count_events(self, counters: HealthCounters) -> None:
        """Carry the loop's and the CAN link's event counts into the health counters."""
        loop, link = self.driver.loop, self.driver.link
        if loop is None or link is None:
            return
        now = {
            "control_cycles_missed": loop.missed,
            "can_frames_dropped": link.dropped,
            "can_frames_bad": link.bad,
        }
        for name, value in now.items():
            delta = value - self._counted.get(name, 0)
            if delta > 0:
                counters.count(name, delta)
            self._counted[name] = value

    def _publish_updates(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                u = self._updates.get(timeout=0.1)
            except queue.Empty:
                continue
            self._status_pub.put(
                CommandStatus(
                    id=u.id,
                    stamp=time.time(),
                    state=u.state,
                    progress=u.progress,
                    reason=u.reason,
                    max_error=u.max_error,
                )
            )

    def close(self) -> None:
        self.driver.close()
        self.bus.close()
