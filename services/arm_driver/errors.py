"""The arm driver's one exception family."""

from __future__ import annotations


class ArmDriverError(Exception):
    """Root of every error the arm driver raises on purpose."""


class SettingsError(ArmDriverError):
    """A setting has a value the driver cannot use."""


class CanLinkError(ArmDriverError):
    """The CAN bus cannot be opened, or a puck did not answer in time."""


class DeviceError(ArmDriverError):
    """A puck is missing, will not wake, or runs firmware the driver does not know."""


class TrajectoryError(ArmDriverError):
    """A trajectory is refused: wrong shape, outside the joint limits, or not starting here."""


class SafetyError(ArmDriverError):
    """The arm may not move now (e-stopped, faulted, or not active)."""


class StoppedError(ArmDriverError):
    """Connecting or bring-up was stopped (SIGTERM/SIGINT) before the arm was up."""
