"""Grasps, plan requests and motion plans (the grasp JSON of conventions.md is `Grasp.to_json`).

Grasp JSON version 1 (conventions.md) holds the palm still while the fingers close. Version 2
adds each grasp's `descent`: metres the palm moves on along its approach (+z) while the fingers
close, 0 for a held grasp, > 0 for a pinch (grasp_planner/pinch.py). A list is written as
version 2, with `"version": 2` and every grasp's `descent`, only when the planner was asked for
pinches; otherwise it is exactly version 1.
"""

from __future__ import annotations

from dataclasses import field
from typing import Annotated, Any

import numpy as np

from stair_grasp.schemas.codec import Message, Struct, register
from stair_grasp.schemas.fields import Array
from stair_grasp.schemas.perception import Scene
from stair_grasp.schemas.types import F64, Joints, Quat, Vec3, struct

PRESHAPE_MAX = 2.44
#: The longest descent a grasp may ask for (m): the approach's own length.
MAX_DESCENT = 0.05
#: The motion plan's segment in which the palm moves on while the hand closes (a pinch), and
#: its reverse, which backs the opened hand off to where the descent began.
DESCENT_SEGMENT, ASCENT_SEGMENT = "descent", "ascent"


@struct
class Pose(Struct):
    """A pose: position in metres and unit quaternion [x, y, z, w]."""

    position: Vec3
    quaternion: Quat

    def _check(self) -> None:
        if abs(float(np.linalg.norm(self.quaternion)) - 1.0) > 1e-3:
            raise ValueError("quaternion is not unit length")

    def to_json(self) -> dict[str, list[float]]:
        return {
            "position": [float(v) for v in self.position],
            "quaternion": [float(v) for v in self.quaternion],
        }


@struct
class Grasp(Struct):
    """One ranked grasp: palm pose (in the list's frame), hand preshape, arm joints (or None)."""

    rank: int
    score: float
    palm_pose: Pose
    spread: float
    preshape: float
    joints: Joints | None = None
    features: dict[str, float] = field(default_factory=dict)
    descent: float = 0.0  # m the palm moves on along +z while the fingers close (a pinch)

    def _check(self) -> None:
        if not 0.0 <= self.descent <= MAX_DESCENT:
            raise ValueError(f"descent {self.descent} outside [0, {MAX_DESCENT}] m")
        if not 0.0 <= self.score <= 1.0:
            raise ValueError(f"score {self.score} outside [0, 1]")
        if not 0.0 <= self.spread <= np.pi + 1e-9:
            raise ValueError(f"spread {self.spread} outside [0, pi]")
        if not 0.0 <= self.preshape <= PRESHAPE_MAX + 1e-9:
            raise ValueError(f"preshape {self.preshape} outside [0, {PRESHAPE_MAX}]")
        if self.rank < 1:
            raise ValueError("rank starts at 1")

    def to_json(self, version: int = 1) -> dict[str, Any]:
        """The grasp as conventions.md's JSON object (version 2: with its descent)."""
        out = {
            "rank": self.rank,
            "score": float(self.score),
            "palm_pose": self.palm_pose.to_json(),
            "spread": float(self.spread),
            "preshape": float(self.preshape),
            "joints": None if self.joints is None else [float(v) for v in self.joints],
            "features": {k: float(v) for k, v in self.features.items()},
        }
        if version >= 2:
            out["descent"] = float(self.descent)
        return out


@register
@struct
class PlanRequest(Message):
    """Ask the grasp planner for ranked grasps, on `scene` or (None) the latest perceived scene."""

    SCHEMA = "stair.PlanRequest"
    VERSION = 2
    request_id: str
    hand_only: bool = False
    top_k: int = 10
    scene: Scene | None = None
    pinch: bool = False  # also offer pinch grasps (grasp JSON version 2)

    def _check(self) -> None:
        if self.top_k < 1:
            raise ValueError("top_k must be >= 1")


@register
@struct
class GraspList(Message):
    """Ranked grasps, best first. Empty with a `reason` when none could be found.

    `counts` tells how many candidates each stage kept; `timings` the seconds each stage took.
    `json_version` is the grasp JSON version `to_json` writes: 2 when pinches were asked for.
    """

    SCHEMA = "stair.GraspList"
    VERSION = 2
    request_id: str
    stamp: float
    frame_id: str = "base"
    grasps: list[Grasp] = field(default_factory=list)
    reason: str = ""
    timings: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    json_version: int = 1

    def to_json(self) -> dict[str, Any]:
        grasps = [g.to_json(self.json_version) for g in self.grasps]
        if self.json_version >= 2:
            return {"version": self.json_version, "frame_id": self.frame_id, "grasps": grasps}
        return {"frame_id": self.frame_id, "grasps": grasps}


@register
@struct
class MotionRequest(Message):
    """Plan arm motions for ranked grasps, trying them in order (the paper's fallback loop).

    `planner` is "prm" or "rrtconnect". `start` is the arm's current joint vector and
    `start_hand` its current hand shape [spread, preshape]: the transit to the pre-grasp is checked
    with that hand, the rest with the grasp's (the hand preshapes at the pre-grasp). None: the
    grasp's hand shape throughout.
    """

    SCHEMA = "stair.MotionRequest"
    VERSION = 2
    request_id: str
    grasps: list[Grasp]
    start: Joints
    start_hand: Annotated[F64, Array("<f8", (2,))] | None = None
    planner: str = "prm"
    timeout: float = 1.0
    lift_height: float = 0.20

    def _check(self) -> None:
        if self.planner not in ("prm", "rrtconnect"):
            raise ValueError(f"unknown planner {self.planner!r}")
        if self.timeout <= 0:
            raise ValueError("timeout must be positive")


@struct
class TrajectorySegment(Struct):
    """A named, timed joint path: positions (T, 7) at `times` (T,), seconds from its start."""

    name: str
    times: Annotated[F64, Array("<f8", (None,))]
    positions: Annotated[F64, Array("<f8", (None, 7))]

    def _check(self) -> None:
        if len(self.times) != len(self.positions) or len(self.times) < 2:
            raise ValueError(f"segment {self.name}: {len(self.times)} times")
        if self.times[0] != 0.0 or (np.diff(self.times) <= 0).any():
            raise ValueError(f"segment {self.name}: times must start at 0 and increase")


@register
@struct
class MotionPlan(Message):
    """The chosen grasp and its segments (approach, grasp, lift, ...), or none with the reasons.

    `rejections` records, for each grasp dropped before the chosen one, why it was dropped.
    """

    SCHEMA = "stair.MotionPlan"
    VERSION = 2
    request_id: str
    grasp: Grasp | None = None
    segments: list[TrajectorySegment] = field(default_factory=list)
    rejections: list[str] = field(default_factory=list)
    reason: str = ""
    planning_time: float = 0.0
