"""The arm driver's settings: one typed object, read once at start-up (environment STAIR_ARM_*).

The CAN transport is configuration only: python-can's `socketcand` interface to the simulator by
default, `STAIR_ARM_CAN_INTERFACE=socketcan STAIR_ARM_CAN_CHANNEL=can0` on a real robot.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Any

from stair_grasp.arm_driver.errors import SettingsError
from stair_grasp.common import scheduling
from stair_grasp.common.barrett import SOCKETCAND_PORT

#: Interfaces whose bit rate is not python-can's to set (`ip link` sets SocketCAN's).
_BITRATE_SET_ELSEWHERE = ("socketcan", "virtual")
TRAJECTORY_CLOCKS = ("wall", "cycles")


@dataclass(frozen=True)
class ArmDriverSettings:
    """Everything the driver is told. Times in seconds."""

    can_interface: str = "socketcand"
    can_channel: str = "can0"
    can_host: str = "127.0.0.1"  # socketcand only
    can_port: int = SOCKETCAND_PORT  # socketcand only
    can_bitrate: int = 1_000_000  # Barrett's 1 Mbit/s, for adapters python-can opens (PEAK)
    control_rate: float = 500.0
    #: For the 7 position replies of one control cycle (and the loop's safety-module poll): a
    #: cycle whose replies are not in by then counts as lost, and the next starts on time. With
    #: the "cycles" trajectory clock it may exceed a period: a lockstep simulator is the clock
    #: (its world waits for the cycle), so waiting for a starved simulator's replies beats
    #: running a cycle blind on old positions.
    reply_timeout: float = 0.0015
    property_timeout: float = 0.02  # for one property reply outside the loop
    wake_time: float = 1.0  # libbarrett waits 1 s after waking pucks
    activate_timeout: float = 60.0  # for the operator's Shift-Activate
    use_hand: bool = True
    # safety module limits (set at start-up): torque in puck units, velocity in m/s
    torque_warning: int = 4731
    torque_fault: int = 5204
    velocity_warning: float = 0.5
    velocity_fault: float = 1.0
    # watchdog
    missed_cycles_to_hold: int = 25  # consecutive missed deadlines
    deadline_slack: float = 1.0  # a cycle ending this many periods past its deadline missed it
    max_stall: float = 0.1  # s: one cycle this late holds at once
    # s without all 7 positions in a cycle: a cut bus is noticed well within 50 ms, a puck or
    # simulator late by less is ridden out; idle after half a second
    lost_replies_hold_after: float = 0.02
    lost_replies_idle_after: float = 0.5
    fast_cycles_to_hold: int = 5  # consecutive cycles over the software velocity limit
    heartbeat_timeout: float = 0.5  # executive heartbeat, while a trajectory runs
    hold_before_idle: float = 2.0  # a hold that its cause outlasts this long ends in idle
    start_tolerance: float = 0.05  # rad: a trajectory must start this close to the arm
    velocity_filter: float = 0.3  # weight of the new difference in the velocity filter
    safety_poll_every: int = 25  # cycles between polls of the safety module's MODE
    state_rate: float = 125.0  # ArmState publications per second
    #: How a trajectory's time advances: "wall", with the loop's clock (a robot, whose physics
    #: runs in real time); "cycles", one period per completed control cycle, as a fixed-period
    #: discrete controller counts it (a lockstep simulator, whose physics advances one period
    #: per cycle, so a slow loop slows the world and the trajectory alike). The watchdog's
    #: deadlines stay on the wall clock either way.
    trajectory_clock: str = "wall"
    #: The control thread's scheduling (common/scheduling.py): "fifo:<1-99>", "nice:<n>" or "".
    #: Real-time FIFO by default, as a robot's host runs libbarrett's loop; on a shared machine
    #: it keeps the loop on time against other processes (bench/arm.py compares them). Without
    #: the permission (CAP_SYS_NICE) the loop runs as it is, after one warning.
    control_scheduling: str = "fifo:10"

    def __post_init__(self) -> None:
        if self.control_rate <= 0 or self.state_rate <= 0:
            raise SettingsError("control_rate and state_rate must be positive")
        if not 0 < self.velocity_filter <= 1:
            raise SettingsError("velocity_filter must be in (0, 1]")
        if self.trajectory_clock not in TRAJECTORY_CLOCKS:
            raise SettingsError(
                f"trajectory_clock {self.trajectory_clock!r} is not one of {TRAJECTORY_CLOCKS}"
            )
        try:
            scheduling.parse(self.control_scheduling)
        except ValueError as exc:
            raise SettingsError(f"control_{exc}") from None
        if self.trajectory_clock == "wall" and self.reply_timeout >= 1.0 / self.control_rate:
            raise SettingsError(
                "reply_timeout must be shorter than one control period (on the wall clock)"
            )

    @property
    def period(self) -> float:
        return 1.0 / self.control_rate

    def can_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of `can.Bus(...)` for the configured transport."""
        kwargs: dict[str, Any] = {"interface": self.can_interface, "channel": self.can_channel}
        if self.can_interface == "socketcand":
            kwargs.update(host=self.can_host, port=self.can_port, tcp_tune=True)
        elif self.can_interface not in _BITRATE_SET_ELSEWHERE:
            kwargs["bitrate"] = self.can_bitrate
        return kwargs

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> ArmDriverSettings:
        """Settings from STAIR_ARM_<FIELD> variables (upper-case field names); others default."""
        source = os.environ if env is None else env
        values: dict[str, Any] = {}
        for f in fields(cls):
            raw = source.get(f"STAIR_ARM_{f.name.upper()}")
            if raw is None:
                continue
            kind = type(getattr(cls, f.name))
            try:
                values[f.name] = raw.lower() in ("1", "true", "yes") if kind is bool else kind(raw)
            except ValueError as exc:
                raise SettingsError(f"STAIR_ARM_{f.name.upper()}={raw!r}: {exc}") from None
        return cls(**values)
