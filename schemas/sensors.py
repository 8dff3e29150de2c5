"""Raw sensor messages: what a camera driver (or the simulator) publishes."""

from __future__ import annotations

from dataclasses import field
from typing import Annotated

import numpy as np

from stair_grasp.schemas.codec import Message, register
from stair_grasp.schemas.fields import Array
from stair_grasp.schemas.types import F32, F64, Depth, Image8, Mat3, Mat4, empty, struct


@register
@struct
class CameraInfo(Message):
    """Intrinsics and extrinsics of one camera (for a rectified stereo pair, of the left camera).

    `T_base_cam` maps camera (OpenCV) coordinates to `base`. `baseline` > 0 marks a rectified stereo
    pair whose right camera sits `baseline` metres along the left camera's +x.
    """

    SCHEMA = "stair.CameraInfo"
    stamp: float
    sensor: str
    frame_id: str
    width: int
    height: int
    K: Mat3
    D: Annotated[F64, Array("<f8", (None,))] = field(default_factory=empty("<f8", 0))
    T_base_cam: Mat4
    baseline: float = 0.0

    def _check(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size {self.width}x{self.height}")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise ValueError("focal lengths must be positive")
        if not np.allclose(self.T_base_cam[3], [0, 0, 0, 1]):
            raise ValueError("T_base_cam is not a homogeneous transform")
        if self.baseline < 0:
            raise ValueError("baseline must be >= 0")


@register
@struct
class Image(Message):
    """An 8-bit intensity (H, W) or RGB (H, W, 3) image."""

    SCHEMA = "stair.Image"
    stamp: float
    seq: int
    sensor: str
    frame_id: str
    data: Image8


@register
@struct
class DepthImage(Message):
    """Z-depth in metres (0 where missing), optionally with the sensor's amplitude image."""

    SCHEMA = "stair.DepthImage"
    stamp: float
    seq: int
    sensor: str
    frame_id: str
    depth: Depth
    amplitude: Annotated[F32, Array("<f4", (None, None))] | None = None

    def _check(self) -> None:
        if (self.depth < 0).any():
            raise ValueError("negative depth")
        if self.amplitude is not None and self.amplitude.shape != self.depth.shape:
            raise ValueError("amplitude and depth differ in shape")


@register
@struct
class StereoImages(Message):
    """A rectified stereo pair taken at one instant (left is the reference camera)."""

    SCHEMA = "stair.StereoImages"
    stamp: float
    seq: int
    sensor: str
    frame_id: str
    left: Image8
    right: Image8

    def _check(self) -> None:
        if self.left.shape != self.right.shape:
            raise ValueError(f"left {self.left.shape} and right {self.right.shape} differ")
