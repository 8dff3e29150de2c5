"""The API service's errors: one root, a few subclasses; routes turn them into HTTP statuses."""

from __future__ import annotations


class ApiError(Exception):
    """Root of the API service's errors."""


class SettingsError(ApiError):
    """A setting (environment or file) that cannot be used."""


class JobNotFoundError(ApiError):
    """No job has that id."""


class IdempotencyConflictError(ApiError):
    """An Idempotency-Key was reused with a different request body."""


class JobStateError(ApiError):
    """The job is not in a state that allows the operation (e.g. cancel of a finished job)."""


class JobAbortedError(ApiError):
    """A running job cannot go on; the message is the reason a person reads."""


class GraspMissedError(JobAbortedError):
    """The hand closed on nothing, or the object slipped out: another try may do better.

    `lifted`: the arm is above the grasp (it missed at verify), not at it."""

    def __init__(self, reason: str, lifted: bool) -> None:
        super().__init__(reason)
        self.lifted = lifted


class ArmOffPlanError(JobAbortedError):
    """The arm stands farther from a segment's start than the segment can make up (a contact
    pushed it, or it stopped short): the driver would refuse the segment, so it is not sent."""


class JobCanceledError(ApiError):
    """A running job was canceled and has stopped."""
