"""Simulator-only messages: ground truth and world control, for tests and evaluation only."""

from __future__ import annotations

from dataclasses import field
from typing import Annotated

from stair_grasp.schemas.codec import Message, Struct, register
from stair_grasp.schemas.fields import Array
from stair_grasp.schemas.grasp import Pose
from stair_grasp.schemas.types import F64, struct


@register
@struct
class GroundTruthRequest(Message):
    """Ask the simulator where its objects truly are."""

    SCHEMA = "stair.GroundTruthRequest"


@struct
class ObjectState(Struct):
    """One simulated object: name, class, true pose and axis-aligned extents (metres)."""

    name: str
    object_class: str
    pose: Pose
    size: Annotated[F64, Array("<f8", (3,))]


@register
@struct
class ObjectPoses(Message):
    """The simulator's ground truth now."""

    SCHEMA = "stair.ObjectPoses"
    stamp: float
    table_height: float
    objects: list[ObjectState] = field(default_factory=list)


@register
@struct
class SimReset(Message):
    """Lay out a new scene: kind "single" or "clutter", or `scene_file` (a JSON scene)."""

    SCHEMA = "stair.SimReset"
    kind: str = "single"
    seed: int = 0
    scene_file: str = ""
    classes: list[str] = field(default_factory=list)

    def _check(self) -> None:
        if self.kind not in ("single", "clutter", "file"):
            raise ValueError(f"unknown scene kind {self.kind!r}")


@register
@struct
class SimStatus(Message):
    """The simulator's answer to a control request."""

    SCHEMA = "stair.SimStatus"
    ok: bool
    reason: str = ""
    objects: list[str] = field(default_factory=list)
