"""Perception's exceptions: one root, PerceptionError, and what each part raises."""

from __future__ import annotations


class PerceptionError(Exception):
    """Root of perception's errors."""


class SettingsError(PerceptionError):
    """A setting that is missing, malformed or out of range."""


class FrameError(PerceptionError):
    """A sensor frame perception cannot use (wrong size, NaNs, no camera info, stale extrinsic)."""


class RecordingError(PerceptionError):
    """A recorded directory of frames that cannot be read or written."""
