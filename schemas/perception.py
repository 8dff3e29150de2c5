"""What perception publishes: clouds and the fused scene."""

from __future__ import annotations

from dataclasses import field
from typing import Annotated

import numpy as np

from stair_grasp.schemas.codec import Message, Struct, register
from stair_grasp.schemas.fields import Array
from stair_grasp.schemas.types import (
    F32,
    F64,
    U8,
    Depth,
    Image8,
    Mat3,
    Mat4,
    Points,
    Viewpoints,
    empty,
    struct,
)


@register
@struct
class PointCloud(Message):
    """A point cloud in `frame_id` (metres), with optional per-point intensity or colour."""

    SCHEMA = "stair.PointCloud"
    stamp: float
    seq: int
    sensor: str
    frame_id: str
    points: Points
    intensity: Annotated[F32, Array("<f4", (None,))] | None = None
    colour: Annotated[U8, Array("|u1", (None, 3))] | None = None
    viewpoints: Viewpoints = field(default_factory=empty("<f8", 0, 3))

    def _check(self) -> None:
        n = len(self.points)
        for name in ("intensity", "colour"):
            extra = getattr(self, name)
            if extra is not None and len(extra) != n:
                raise ValueError(f"{name} has {len(extra)} rows for {n} points")


@struct
class CameraView(Struct):
    """One camera's view of the scene: intrinsics, pose, image and depth registered to the image."""

    name: str
    K: Mat3
    T_base_cam: Mat4
    image: Image8 | None = None
    depth: Depth | None = None

    def _check(self) -> None:
        image, depth = self.image, self.depth
        if image is not None and depth is not None and image.shape[:2] != depth.shape:
            raise ValueError(f"camera {self.name}: image and depth differ in size")


@register
@struct
class Scene(Message):
    """The fused scene: the cloud in `base`, the table plane and each camera's registered view.

    `table_plane` is (a, b, c, d): unit normal (a, b, c) pointing up, n·p + d = 0 on the table.
    `sensors_missing` names the sensors that did not contribute to this scene.
    """

    SCHEMA = "stair.Scene"
    stamp: float
    seq: int
    frame_id: str = "base"
    points: Points
    viewpoints: Viewpoints = field(default_factory=empty("<f8", 0, 3))
    table_plane: Annotated[F64, Array("<f8", (4,))] | None = None
    cameras: list[CameraView] = field(default_factory=list)
    sensors_missing: list[str] = field(default_factory=list)

    def _check(self) -> None:
        plane = self.table_plane
        if plane is not None and abs(float(np.linalg.norm(plane[:3])) - 1.0) > 1e-3:
            raise ValueError("table_plane normal is not a unit vector")
