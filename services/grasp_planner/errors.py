"""The grasp planner's one exception family."""

from __future__ import annotations


class PlannerError(Exception):
    """Root of every error the grasp planner raises on purpose."""


class SettingsError(PlannerError):
    """A setting has a value the planner cannot use."""


class SceneInputError(PlannerError):
    """A scene file or message cannot be planned on: unreadable, empty, not finite, or implausible
    (millimetres, the wrong frame)."""


class ModelError(PlannerError):
    """A learned model file is missing, unsafe or of the wrong shape."""
