"""Frames to one Scene, in timed stages.

Per sensor (cached per frame, so a slower sensor's last frame is not recomputed): depth in its
camera frame (ToF: filtered depth; stereo: SGBM), points through the extrinsic into `base`, the
workspace crop, statistical outlier removal (each sensor's outliers against its own density) and
voxel down-sampling: ToF outliers on its pixel grid before down-sampling, stereo outliers by a
k-d tree after it (a stereo pair has several pixels per voxel). Then the union on the voxel
grid, the table plane (RANSAC, then tracked by least squares while it holds), and per camera
a depth image registered to its image (its own depth, filled where it has none with the fused
cloud seen from that camera).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from stair_grasp.common.imaging import amplitude_image, register_depth
from stair_grasp.common.voxels import voxel_means
from stair_grasp.perception import fusion
from stair_grasp.perception.errors import FrameError, PerceptionError
from stair_grasp.perception.geometry import backproject, backproject_image, transform
from stair_grasp.perception.inputs import SensorFrame
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.perception.stereo import StereoMatcher
from stair_grasp.perception.tof import filter_tof_depth
from stair_grasp.schemas import CameraInfo, CameraView, DepthImage, Scene

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SensorCloud:
    """What one sensor frame gives: its cropped points in `base`, its view, its own depth."""

    sensor: str
    points: np.ndarray  # (N, 3) float64, base
    view: CameraView  # depth: the sensor's own depth, 0 where missing
    viewpoint: np.ndarray  # (3,) camera origin in base


def _same_camera(a: CameraInfo, b: CameraInfo) -> bool:
    """Whether two camera infos describe the same camera (their stamps aside)."""
    return a is b or (
        np.array_equal(a.K, b.K)
        and np.array_equal(a.T_base_cam, b.T_base_cam)
        and a.baseline == b.baseline
    )


class Timings(dict[str, float]):
    """Wall-clock seconds per stage of one run; `cpu` holds the process CPU seconds of each
    (what the stage costs whatever else the machine runs)."""

    def __init__(self) -> None:
        super().__init__()
        self.cpu: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self[name] = self.get(name, 0.0) + time.perf_counter() - t0
            self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - c0

    def add(self, other: Timings) -> None:
        """Count another run's stages in this one."""
        for name, seconds in other.items():
            self[name] = self.get(name, 0.0) + seconds
            self.cpu[name] = self.cpu.get(name, 0.0) + other.cpu[name]


class Pipeline:
    """Turns aligned sensor frames into a Scene; `run()` returns it with per-stage timings."""

    def __init__(self, settings: PerceptionSettings) -> None:
        self.settings = settings
        self._stereo = StereoMatcher(settings)
        self._cache: dict[str, tuple[SensorFrame, SensorCloud]] = {}
        self.failures: dict[str, str] = {}  # sensors left out of the last run, and why
        self._table = fusion.TableTracker(
            settings.plane_threshold, settings.plane_trials, settings.plane_sample, settings.seed
        )

    def sensor_cloud(self, f: SensorFrame, timings: Timings | None = None) -> SensorCloud:
        """The cleaned cloud of one frame (computed once per frame and camera)."""
        cached = self._cache.get(f.sensor)
        if (
            cached is not None
            and cached[0].frame is f.frame
            and _same_camera(cached[0].info, f.info)
        ):
            return cached[1]
        s, info, frame = self.settings, f.info, f.frame
        timings = Timings() if timings is None else timings
        with timings.stage(f"{f.sensor}.depth"):
            if isinstance(frame, DepthImage):
                depth = filter_tof_depth(frame.depth, frame.amplitude, info.K[0, 0], s)
                image = amplitude_image(frame.amplitude, frame.depth)
            else:
                pair = self._stereo.depth(frame.left, frame.right, info.K[0, 0], info.baseline)
                depth, image = pair.depth, frame.left
        T = info.T_base_cam
        if isinstance(frame, DepthImage):
            points = self._organised_points(f.sensor, depth, info, timings)
        else:
            with timings.stage(f"{f.sensor}.points"):
                points = fusion.crop(transform(backproject(depth, info.K), T), *s.workspace)
                points, _ = voxel_means(points, s.voxel_size)
            with timings.stage(f"{f.sensor}.outliers"):
                points = fusion.remove_outliers(
                    points, s.outlier_neighbours, s.outlier_std, s.outlier_radius
                )
        view = CameraView(name=f.sensor, K=info.K, T_base_cam=T, image=image, depth=depth)
        cloud = SensorCloud(f.sensor, points, view, T[:3, 3].copy())
        self._cache[f.sensor] = (f, cloud)
        return cloud

    def _organised_points(
        self, sensor: str, depth: np.ndarray, info: CameraInfo, timings: Timings
    ) -> np.ndarray:
        """A depth camera's cleaned points: outliers found on its pixel grid (cheaper than a
        k-d tree, and its pixels are about a voxel apart), then voxel down-sampling."""
        s = self.settings
        with timings.stage(f"{sensor}.points"):
            grid = transform(backproject_image(depth, info.K), info.T_base_cam)
            valid = (depth > 0) & fusion.inside(grid, *s.workspace)
        with timings.stage(f"{sensor}.outliers"):
            keep = fusion.organised_inliers(
                grid, valid, s.outlier_neighbours, s.outlier_std, s.outlier_radius
            )
        with timings.stage(f"{sensor}.points"):
            points, _ = voxel_means(grid[keep], s.voxel_size)
        return points

    def run(
        self, frames: dict[str, SensorFrame], missing: list[str], seq: int = 0
    ) -> tuple[Scene, Timings]:
        """Fuse the frames into a Scene (stamp: the newest frame's); `missing` is passed on.

        A frame that cannot be used (FrameError) leaves its sensor out: it joins the scene's
        `sensors_missing`, with the reason in `self.failures` until the next run.
        """
        s = self.settings
        timings = Timings()
        self.failures = {}
        clouds, used = [], []
        done = self._sensor_clouds(frames)
        for (name, f), (cloud, own) in zip(sorted(frames.items()), done, strict=True):
            timings.add(own)
            if isinstance(cloud, FrameError):
                self.failures[name] = str(cloud)
            else:
                clouds.append(cloud)
                used.append(f)
        if not clouds:
            raise PerceptionError(f"no sensor frame to fuse ({self.failures or 'none given'})")
        with timings.stage("merge"):
            merged = np.concatenate([c.points for c in clouds])
            points, _ = voxel_means(merged, s.voxel_size)
        with timings.stage("plane"):
            try:
                plane = self._table.update(points)
            except PerceptionError as exc:
                log.debug("no table plane in this scene: %s", exc)
                plane = None
        with timings.stage("register"):
            cameras = [self._registered(c, points) for c in clouds]
        scene = Scene(
            stamp=max(f.frame.stamp for f in used),
            seq=seq,
            frame_id="base",
            points=points.astype(np.float32),
            viewpoints=np.array([c.viewpoint for c in clouds]),
            table_plane=plane,
            cameras=cameras,
            sensors_missing=sorted({*missing, *self.failures}),
        )
        return scene, timings

    def _sensor_clouds(
        self, frames: dict[str, SensorFrame]
    ) -> list[tuple[SensorCloud | FrameError, Timings]]:
        """Each frame's cloud (or why it has none) with its stage timings, in sensor order;
        with `parallel_sensors`, each sensor in its own thread (OpenCV, scipy and most of
        numpy release the GIL), so a stage's CPU time there includes the other sensor's."""

        def one(f: SensorFrame) -> tuple[SensorCloud | FrameError, Timings]:
            timings = Timings()
            try:
                return self.sensor_cloud(f, timings), timings
            except FrameError as exc:
                return exc, timings

        ordered = [f for _, f in sorted(frames.items())]
        if not self.settings.parallel_sensors or len(ordered) < 2:
            return [one(f) for f in ordered]
        with ThreadPoolExecutor(len(ordered), thread_name_prefix="sensor") as pool:
            return list(pool.map(one, ordered))

    @staticmethod
    def _registered(cloud: SensorCloud, points: np.ndarray) -> CameraView:
        """The camera's view with its depth holes filled from the fused cloud."""
        own = cloud.view.depth
        assert own is not None
        fill = register_depth(points, cloud.view.K, cloud.view.T_base_cam, own.shape, splat=1)
        depth = np.where(own > 0, own, fill).astype(np.float32)
        v = cloud.view
        return CameraView(name=v.name, K=v.K, T_base_cam=v.T_base_cam, image=v.image, depth=depth)
