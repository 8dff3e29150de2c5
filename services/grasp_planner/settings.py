"""The grasp planner's settings: typed parameter structs per pipeline stage, read once.

Defaults, then a TOML file (`STAIR_PLANNER_CONFIG`, sections named after the structs' fields of
`PlannerSettings`, e.g. `[orientations] per_point = 30`), then `STAIR_PLANNER_<FIELD>` variables
for the top-level values (common.settings converts them). Stages receive their own struct; none
of them reads configuration.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from stair_grasp.common.robot import params
from stair_grasp.common.settings import env_values, merged, read_toml
from stair_grasp.grasp_planner.arm_collision import DEFAULT_PADDING
from stair_grasp.grasp_planner.errors import SettingsError

ORIENTATION_MODES = ("uniform", "informed", "mixed")


@dataclass(frozen=True)
class SceneChecks:
    """What a plausible cloud in `base` looks like (metres); outside it the input is refused."""

    max_extent: float = 6.0  # bounding-box diagonal: more is millimetres or a far-off frame
    min_extent: float = 0.01  # less is a cloud in kilometres, or one point repeated
    max_median_height: float = 0.8  # above the shoulder: a camera-frame cloud (z = depth)
    max_median_distance: float = 3.0  # from the shoulder: not the robot's scene


@dataclass(frozen=True)
class PointParams:
    """Stage 1-2: grasp points, from the 2-D image classifier or sampled from the cloud."""

    count: int = 50  # grasp points kept
    use_images: bool = True  # False: always sample the cloud
    image_cameras: tuple[str, ...] = ("tof",)  # the views the image classifier was trained on
    image_share: float = 0.5  # at most this share of the points from images, the rest sampled
    image_stride: int = 6  # pixels between the image classifier's test patches
    image_min_separation: int = 12  # pixels between two kept image points
    image_min_probability: float = 0.3  # image points scored below this are not kept
    voxel: float = 0.01  # cloud sampling: one point per voxel of this size
    table_clearance: float = 0.01  # points this close to the table plane are the table
    max_reach: float = 1.1  # from the shoulder: farther points cannot be grasped
    min_height: float = -0.5  # below the shoulder: nothing to grasp there

    def __post_init__(self) -> None:
        if self.count < 1 or not 0.0 <= self.image_share <= 1.0 or self.voxel <= 0:
            raise SettingsError("count must be >= 1, image_share in [0, 1], voxel > 0")


@dataclass(frozen=True)
class OrientationParams:
    """Stage 3: hand orientations per point; `mode` uniform (the paper), informed or mixed."""

    per_point: int = 20
    mode: str = "mixed"
    uniform_fraction: float = 0.25  # in "mixed": this share is drawn uniformly over SO(3)
    normal_radius: float = 0.02  # neighbourhood that gives a surface normal
    object_radius: float = 0.06  # neighbourhood that gives the object's principal axes
    standoff: tuple[float, float] = (0.01, 0.05)  # palm surface to grasp point, along the approach
    jitter: float = 0.15  # rad of random tilt around informed proposals
    centre_radius: float = 0.08  # palms slide onto the centroid of the object this near (0: off)
    object_gap: float = 0.015  # cloud points closer than this in a chain are one object

    def __post_init__(self) -> None:
        if self.mode not in ORIENTATION_MODES:
            raise SettingsError(f"orientation mode must be one of {ORIENTATION_MODES}")
        if self.per_point < 1 or not 0.0 <= self.uniform_fraction <= 1.0:
            raise SettingsError("per_point must be >= 1 and uniform_fraction in [0, 1]")


@dataclass(frozen=True)
class IKParams:
    """Stage 4: arm inverse kinematics; solutions nearest `reference` are chosen."""

    redundancy_samples: int = 7  # J3 angles tried per target
    reference: tuple[float, ...] = tuple(params.WAM_READY)


@dataclass(frozen=True)
class FingerParams:
    """Stage 5: finger configurations tried in order, the first collision-free one is kept."""

    spreads: tuple[float, ...] = (0.0, math.pi / 3)
    preshapes: tuple[float, ...] = (0.7, 1.1, 0.35)
    tolerance: float = params.COLLISION_TOLERANCE
    arm_clearance: float = DEFAULT_PADDING  # arm links (not the hand) keep this far from the cloud

    def __post_init__(self) -> None:
        lo, hi = params.SPREAD_RANGE
        if not self.spreads or not all(lo <= s <= hi for s in self.spreads):
            raise SettingsError(f"spreads must be in [{lo}, {hi}]")
        plo, phi = params.PRESHAPE_RANGE
        if not self.preshapes or not all(plo <= p <= phi for p in self.preshapes):
            raise SettingsError(f"preshapes must be in [{plo}, {phi}]")


@dataclass(frozen=True)
class PinchParams:
    """Pinch candidates (pinch.py): top-down on low objects, the palm moving on as it closes."""

    max_top: float = 0.035  # objects whose top is at most this above the table (m)
    max_width: float = 0.08  # and whose footprint is at most this across their axis (m)
    stations: int = 3  # places along the object's axis, about its balance point
    station_spacing: float = 0.025  # between them (m)
    tilts: tuple[float, ...] = (0.0, -0.35, 0.35)  # closing axis turned from across the object
    preshape: float = 1.2  # the fingers' tips sweep in along the table under a compliant arm
    clearance: float = 0.001  # the open fingertips above the table (m)
    descent: float = 0.025  # how far the palm moves on along its approach while closing (m)
    floor: float = 0.01  # cloud points this near the table are its noise, not obstacles (m)

    def __post_init__(self) -> None:
        lo, hi = params.PRESHAPE_RANGE
        if not lo <= self.preshape <= hi or self.stations < 1 or not self.tilts:
            raise SettingsError(f"pinch preshape must be in [{lo}, {hi}], stations >= 1, tilts")
        if self.station_spacing <= 0.0:
            raise SettingsError("pinch station_spacing must be > 0")
        if self.descent <= 0.0 or self.clearance < 0.0 or self.max_top <= 0.0:
            raise SettingsError("pinch descent and max_top must be > 0, clearance >= 0")


@dataclass(frozen=True)
class PlannerSettings:
    """Everything the planner is told."""

    seed: int = 0
    top_k: int = 10
    max_candidates: int = 1000  # points x orientations are cut to this many before IK
    deep_first: int = 5  # this many best-scored: the object deepest in the hand first (ranking)
    max_hidden: float = 0.1  # held grasps whose hand_hidden is above this are dropped
    standing_first: bool = True  # held grasps whose grasp_top > pinch.max_top rank first
    grasp_model: str = ""  # path of the grasp classifier; "" = the packaged one
    point_model: str = ""  # path of the 2-D grasp-point classifier; "" = the packaged one
    pinch_model: str = ""  # path of the pinch classifier; "" = the packaged one
    scene_checks: SceneChecks = field(default_factory=SceneChecks)
    points: PointParams = field(default_factory=PointParams)
    orientations: OrientationParams = field(default_factory=OrientationParams)
    ik: IKParams = field(default_factory=IKParams)
    fingers: FingerParams = field(default_factory=FingerParams)
    pinch: PinchParams = field(default_factory=PinchParams)

    def __post_init__(self) -> None:
        if self.top_k < 1 or self.max_candidates < 1 or self.deep_first < 0:
            raise SettingsError("top_k and max_candidates must be >= 1, deep_first >= 0")
        if not 0.0 <= self.max_hidden <= 1.0:
            raise SettingsError("max_hidden is a share of the hand: in [0, 1]")

    @classmethod
    def load(cls, env: Mapping[str, str] | None = None) -> PlannerSettings:
        """Defaults, then the TOML file named by STAIR_PLANNER_CONFIG, then STAIR_PLANNER_*."""
        source = os.environ if env is None else env
        settings = cls()
        path = source.get("STAIR_PLANNER_CONFIG")
        if path:
            settings = settings.with_toml(Path(path))
        return replace(settings, **env_values(cls, "STAIR_PLANNER_", source, SettingsError))

    def with_toml(self, path: Path) -> PlannerSettings:
        """These settings overridden by a TOML file's keys."""
        return merged(self, read_toml(path, SettingsError), str(path), SettingsError)
