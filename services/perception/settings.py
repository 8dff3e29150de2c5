"""Perception's settings: one typed object from defaults, a TOML file and the environment.

`PerceptionSettings.load()` reads the TOML file named by STAIR_PERCEPTION_CONFIG (keys at the top
level or under [perception]) and then STAIR_PERCEPTION_<FIELD> variables, which win. Lengths in
metres, times in seconds.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, replace

from stair_grasp.common import table_plane
from stair_grasp.common.settings import env_values, merged, read_toml
from stair_grasp.perception.errors import SettingsError

ENV_PREFIX = "STAIR_PERCEPTION_"


@dataclass(frozen=True)
class PerceptionSettings:
    """Everything perception is told."""

    sensors: str = "tof,stereo"  # the sensors a full scene has (reported when missing)
    # --- timing
    sync_tolerance: float = 0.15  # frames fused together lie this close in stamp
    sensor_timeout: float = 1.0  # a sensor with no frame for this long has stopped
    info_timeout: float = 10.0  # camera info (the extrinsic) older than this is stale
    max_rate: float = 15.0  # scenes per second at most
    # each sensor's frame processed in its own thread: off, as on 2 busy cores it took ~10 %
    # more wall and CPU time than in turn (SGBM and the k-d tree are multi-threaded already)
    parallel_sensors: bool = False
    # --- stereo (OpenCV SGBM on the rectified pair)
    # disparities [32, 96) at f 493 px, B 0.12 m: depths 0.62-1.85 m, the mast's view of the table
    # (the workspace's farthest point at 1.44 m is 41 px; the top of a 0.22 m object at its near
    # edge, 0.64 m, is 92 px: a narrower multiple of 16 would miss one or the other)
    min_disparity: int = 32
    num_disparities: int = 64  # a multiple of 16
    block_size: int = 5
    # SGBM on the pair shrunk this many times (stereo.py): 2 costs ~1/6 the CPU but doubles the
    # stereo points' error (median 3.8 mm against 1.9 mm on the test scene)
    stereo_downsample: int = 1
    uniqueness_ratio: int = 10
    speckle_window: int = 100
    speckle_range: int = 2
    lr_max_diff: int = 1  # left-right consistency, pixels
    min_texture: float = 6.0  # confidence: mean |d/dx| of grey levels over a block
    stereo_max_depth: float = 2.5
    stereo_veil_angle: float = 10.0  # degrees: see geometry.drop_depth_edges
    # --- time of flight
    tof_min_amplitude: float = 0.06
    tof_veil_angle: float = 10.0  # degrees: flying pixels, see geometry.drop_depth_edges
    tof_max_depth: float = 4.0
    # --- fusion
    voxel_size: float = 0.004
    outlier_neighbours: int = 6
    outlier_std: float = 2.0
    outlier_radius: float = 0.02  # fewer than `outlier_neighbours` points this close: outlier
    x_min: float = 0.20
    x_max: float = 1.10
    y_min: float = -0.65
    y_max: float = 0.65
    z_min: float = -0.15
    z_max: float = 0.50
    plane_threshold: float = table_plane.THRESHOLD
    plane_trials: int = table_plane.TRIALS
    plane_sample: int = table_plane.SAMPLE
    seed: int = 0

    def __post_init__(self) -> None:
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise SettingsError("num_disparities must be a positive multiple of 16")
        k = self.stereo_downsample
        if k < 1 or self.num_disparities % (16 * k) or self.min_disparity % k:
            raise SettingsError(
                "stereo_downsample must be positive and divide min_disparity and "
                "num_disparities / 16"
            )
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise SettingsError("block_size must be odd and positive")
        if not (self.x_min < self.x_max and self.y_min < self.y_max and self.z_min < self.z_max):
            raise SettingsError("the workspace crop is empty")
        for name in ("voxel_size", "sync_tolerance", "sensor_timeout", "info_timeout", "max_rate"):
            if not getattr(self, name) > 0:
                raise SettingsError(f"{name} must be positive")
        if not self.sensor_names:
            raise SettingsError("no sensors named")

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return tuple(s.strip() for s in self.sensors.split(",") if s.strip())

    @property
    def workspace(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The crop box in `base`: (lower corner, upper corner)."""
        return (self.x_min, self.y_min, self.z_min), (self.x_max, self.y_max, self.z_max)

    @classmethod
    def load(cls, env: Mapping[str, str] | None = None) -> PerceptionSettings:
        """Defaults, then the TOML file of STAIR_PERCEPTION_CONFIG, then STAIR_PERCEPTION_*."""
        source = os.environ if env is None else env
        settings = cls()
        config = source.get(f"{ENV_PREFIX}CONFIG")
        if config:
            table = read_toml(config, SettingsError)
            settings = merged(settings, table.get("perception", table), config, SettingsError)
        return replace(settings, **env_values(cls, ENV_PREFIX, source, SettingsError))
