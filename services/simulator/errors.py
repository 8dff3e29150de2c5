"""The simulator's one exception family: every error it raises on purpose is a SimulatorError."""

from __future__ import annotations


class SimulatorError(Exception):
    """Root of every error the simulator raises on purpose."""


class ObjectError(SimulatorError):
    """An object description is invalid (unknown class, bad size, unreadable mesh)."""


class SceneError(SimulatorError):
    """A scene cannot be generated, parsed or loaded."""


class ObjectsLeftError(SceneError):
    """Every object of a scene left the workspace while settling."""


class ModelError(SimulatorError):
    """The MuJoCo model cannot be built from the robot description and the scene."""


class CommandError(SimulatorError):
    """A physics command (torques, finger targets) has the wrong shape or non-finite values."""
