"""Health and grasp jobs: how services and jobs report themselves."""

from __future__ import annotations

from dataclasses import field

from stair_grasp.schemas.codec import Message, register
from stair_grasp.schemas.grasp import Grasp
from stair_grasp.schemas.types import struct

JOB_STATUSES = ("accepted", "executing", "canceling", "succeeded", "canceled", "aborted")
JOB_STAGES = ("perceive", "plan", "move", "grasp", "lift", "verify", "place", "recover", "done")
HEALTH_STATES = ("starting", "ok", "degraded", "error")


@register
@struct
class Health(Message):
    """A service's health: state, counters (e.g. bad messages per key) and what it is missing."""

    SCHEMA = "stair.Health"
    service: str
    stamp: float
    state: str
    counters: dict[str, int] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)
    detail: str = ""

    def _check(self) -> None:
        if self.state not in HEALTH_STATES:
            raise ValueError(f"unknown health state {self.state!r}")


@register
@struct
class GraspJob(Message):
    """A grasp job as the executive sees it (the HTTP job resource, on the bus)."""

    SCHEMA = "stair.GraspJob"
    VERSION = 2
    id: str
    status: str
    stage: str
    reason: str = ""
    grasp: Grasp | None = None
    timings: dict[str, float] = field(default_factory=dict)
    stamp: float = 0.0

    def _check(self) -> None:
        if self.status not in JOB_STATUSES:
            raise ValueError(f"unknown job status {self.status!r}")
        if self.stage and self.stage not in JOB_STAGES:
            raise ValueError(f"unknown job stage {self.stage!r}")
