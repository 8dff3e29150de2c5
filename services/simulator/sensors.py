"""Simulated cameras on the robot frame: a SwissRanger-like time-of-flight camera and a
Bumblebee2-like rectified stereo pair, rendered with mujoco.Renderer (set MUJOCO_GL=egl).

Each camera is a pinhole with square pixels at a fixed pose `T_base_cam` (OpenCV frame: +z along
the optical axis, +x right, +y down; p_base = T_base_cam @ p_cam). The renderer's GL camera is
set straight from K and T_base_cam, so a rendered pixel (u, v) is the ray K^-1 [u, v, 1].

- ToF (176x144): z-depth and amplitude. The amplitude falls with the surface's albedo, the cosine
  of the incidence angle and 1/d^2; pixels whose (noisy) amplitude is below `min_amplitude` drop
  out (dark or grazing surfaces), depth noise grows as the amplitude falls, and pixels across a
  depth edge become "flying pixels" that mix the near and far depths.
- Stereo (640x480, 12 cm baseline): left and right RGB images of a rectified pair (same K,
  parallel axes, the right camera `baseline` along the left camera's +x), with sensor noise.
  It publishes images only; depth from stereo is perception's job.

A camera's renderer holds a GL context: create and use each camera on one thread. `capture`
reads `data` once, while it builds the render scene (pass the world's lock to hold it just then),
so a ToF frame's depth and amplitude, and both images of a stereo pair, show one instant.
"""

from __future__ import annotations

import contextlib
from contextlib import AbstractContextManager
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from stair_grasp.common.imaging import look_at
from stair_grasp.schemas import CameraInfo, DepthImage, StereoImages
from stair_grasp.simulator.errors import SimulatorError

#: Mast on the robot frame behind the arm (base frame, metres) and the point the cameras look at.
MAST_TOF_POSITION = (-0.15, 0.0, 0.62)
MAST_STEREO_POSITION = (-0.15, 0.06, 0.55)  # the left camera; the right one is at y = -0.06
LOOK_AT = (0.575, 0.0, -0.10)  # the middle of the workspace on the table top

_Lock = AbstractContextManager[object]


class SensorError(SimulatorError):
    """A camera cannot be built or asked to render."""


@dataclass(frozen=True)
class Pinhole:
    """Square-pixel pinhole intrinsics; the principal point defaults to the image centre."""

    width: int
    height: int
    focal: float  # pixels
    cx: float | None = None
    cy: float | None = None

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or not self.focal > 0:
            raise SensorError(f"bad intrinsics {self}")

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the usual name of the matrix)
        cx = (self.width - 1) / 2 if self.cx is None else self.cx
        cy = (self.height - 1) / 2 if self.cy is None else self.cy
        return np.array([[self.focal, 0.0, cx], [0.0, self.focal, cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ToFSettings:
    """A SwissRanger SR4000-like camera: 176x144, ~44x35 degrees, amplitude-dependent noise."""

    intrinsics: Pinhole = field(default_factory=lambda: Pinhole(176, 144, 222.0))
    rate_hz: float = 10.0
    min_range: float = 0.1  # m: nearer surfaces saturate the pixel
    max_range: float = 5.0  # m: the modulation's unambiguous range
    amplitude_scale: float = 1.0  # amplitude of a white surface facing the camera at 1 m
    amplitude_noise: float = 0.01
    min_amplitude: float = 0.05  # below this a pixel drops out
    depth_noise: float = 0.003  # m, standard deviation at `reference_amplitude`
    reference_amplitude: float = 0.5
    max_depth_noise: float = 0.03
    edge_jump: float = 0.03  # m: a 3x3 depth spread beyond this marks a depth edge
    flying_fraction: float = 0.6  # share of edge pixels that become flying pixels
    seed: int = 0


@dataclass(frozen=True)
class StereoSettings:
    """A Bumblebee2-like rectified pair: 640x480, 3.8 mm lenses (~66 degrees), 12 cm baseline."""

    intrinsics: Pinhole = field(default_factory=lambda: Pinhole(640, 480, 493.0))
    baseline: float = 0.12
    rate_hz: float = 5.0
    image_noise: float = 2.0  # grey levels, standard deviation
    seed: int = 1


class _PinholeRenderer:
    """A mujoco.Renderer whose GL camera is set from a pinhole K and a pose T_base_cam."""

    def __init__(self, model: mujoco.MjModel, intrinsics: Pinhole) -> None:
        self.model, self.intrinsics = model, intrinsics
        vis = model.vis.global_
        if intrinsics.width > vis.offwidth or intrinsics.height > vis.offheight:
            raise SensorError(
                f"{intrinsics.width}x{intrinsics.height} exceeds the model's offscreen buffer "
                f"{vis.offwidth}x{vis.offheight}"
            )
        try:
            self.renderer = mujoco.Renderer(model, intrinsics.height, intrinsics.width)
        except Exception as exc:  # GL set-up failures come as several types
            raise SensorError(f"cannot open a renderer (is MUJOCO_GL=egl set?): {exc}") from exc
        self.near = float(model.vis.map.znear * model.stat.extent)
        self.far = float(model.vis.map.zfar * model.stat.extent)

    def update(self, data: mujoco.MjData, lock: _Lock) -> None:
        """Take the scene's geometry from `data` (holding `lock` just for that)."""
        with lock:
            self.renderer.update_scene(data)
        _add_room_light(self.renderer.scene)

    def aim(self, T_base_cam: np.ndarray) -> None:
        """Point the GL camera: pose T_base_cam, frustum from the pinhole K."""
        K, w, h, n = self.intrinsics.K, self.intrinsics.width, self.intrinsics.height, self.near
        R, p = T_base_cam[:3, :3], T_base_cam[:3, 3]
        for cam in self.renderer.scene.camera:
            cam.pos[:] = p
            cam.forward[:] = R[:, 2]
            cam.up[:] = -R[:, 1]
            cam.frustum_near, cam.frustum_far = n, self.far
            cam.frustum_top = n * (K[1, 2] + 0.5) / K[1, 1]
            cam.frustum_bottom = -n * (h - 0.5 - K[1, 2]) / K[1, 1]
            cam.frustum_center = n * (w - 1 - 2 * K[0, 2]) / (2 * K[0, 0])
            cam.frustum_width = 0.0  # 0: left and right follow the aspect ratio

    def depth(self) -> np.ndarray:
        """Z-depth (H, W) of the current scene from the current aim."""
        self.renderer.enable_depth_rendering()
        out: np.ndarray = self.renderer.render()
        self.renderer.disable_depth_rendering()
        return out

    def segmentation(self) -> np.ndarray:
        """(H, W, 2) object id and type of each pixel (-1 where nothing)."""
        self.renderer.enable_segmentation_rendering()
        out: np.ndarray = self.renderer.render()
        self.renderer.disable_segmentation_rendering()
        return out

    def rgb(self) -> np.ndarray:
        out: np.ndarray = self.renderer.render()
        return out

    def close(self) -> None:
        self.renderer.close()


def _add_room_light(scene: mujoco.MjvScene) -> None:
    """A ceiling light above the table, added to the render scene (the model has none)."""
    if scene.nlight >= len(scene.lights):
        return
    light = scene.lights[scene.nlight]
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    light.pos[:] = (0.5, 0.0, 2.0)
    direction = np.array([0.2, 0.1, -1.0])
    light.dir[:] = direction / np.linalg.norm(direction)
    light.ambient[:] = (0.25, 0.25, 0.25)
    light.diffuse[:] = (0.55, 0.55, 0.55)
    light.specular[:] = (0.1, 0.1, 0.1)
    light.castshadow = False
    light.headlight = False
    scene.nlight += 1


def _camera_info(
    sensor: str,
    frame_id: str,
    intrinsics: Pinhole,
    T: np.ndarray,
    stamp: float,
    baseline: float = 0.0,
) -> CameraInfo:
    return CameraInfo(
        stamp=stamp,
        sensor=sensor,
        frame_id=frame_id,
        width=intrinsics.width,
        height=intrinsics.height,
        K=intrinsics.K,
        T_base_cam=np.array(T, dtype=float),
        baseline=baseline,
    )


def _tangent(points: np.ndarray, axis: int) -> np.ndarray:
    """The one-sided difference of (H, W, 3) points along an image axis that changes depth
    least: on the surface's own side of a depth edge, so edges keep their surface's normal."""
    d = np.diff(points, axis=axis)
    pad = [(0, 0)] * 3
    pad[axis] = (1, 0)
    back = np.pad(d, pad, mode="edge")
    pad[axis] = (0, 1)
    fwd = np.pad(d, pad, mode="edge")
    return np.where(np.abs(back[..., 2:]) <= np.abs(fwd[..., 2:]), back, fwd)


def _rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) camera-frame rays [x/z, y/z, 1] of every pixel."""
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)


class ToFCamera:
    """A time-of-flight camera: `capture(data)` -> DepthImage with depth and amplitude."""

    sensor = "tof"
    frame_id = "tof_optical"

    def __init__(
        self, model: mujoco.MjModel, T_base_cam: np.ndarray, settings: ToFSettings | None = None
    ) -> None:
        self.settings = settings or ToFSettings()
        self.T_base_cam = np.asarray(T_base_cam, dtype=float)
        i = self.settings.intrinsics
        self._render = _PinholeRenderer(model, i)
        self._rays = _rays(i.K, i.width, i.height)
        self._ray_length = np.linalg.norm(self._rays, axis=-1)  # range per unit z-depth
        self._unit = self._rays / self._ray_length[..., None]
        rgba = model.geom_rgba[:, :3]
        self._albedo = (rgba @ np.array([0.3, 0.59, 0.11])).astype(float)
        self._rng = np.random.default_rng(self.settings.seed)
        self._seq = 0

    def info(self, stamp: float = 0.0) -> CameraInfo:
        return _camera_info(
            self.sensor, self.frame_id, self.settings.intrinsics, self.T_base_cam, stamp
        )

    def capture(
        self,
        data: mujoco.MjData,
        stamp: float | None = None,
        lock: _Lock | None = None,
    ) -> DepthImage:
        """Render one frame; `stamp` defaults to the simulated time data.time."""
        s, lock = self.settings, lock or contextlib.nullcontext()
        stamp = float(data.time) if stamp is None else stamp
        self._render.update(data, lock)
        self._render.aim(self.T_base_cam)
        z = self._render.depth().astype(float)
        seg = self._render.segmentation()
        geom = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        hit = (geom >= 0) & (z < self._render.far * 0.99)
        points = self._rays * z[..., None]
        rng = self._rng
        # amplitude: albedo * cos(incidence) / d^2, from the depth image's own surface normals
        normal = np.cross(_tangent(points, axis=1), _tangent(points, axis=0))
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True) + 1e-12
        cos = np.abs(np.sum(normal * self._unit, axis=-1))
        rng_dist = z * self._ray_length
        albedo = np.where(hit, self._albedo[np.maximum(geom, 0)], 0.0)
        amplitude = s.amplitude_scale * albedo * cos / np.maximum(rng_dist, 0.05) ** 2
        amplitude += rng.normal(0.0, s.amplitude_noise, amplitude.shape)
        amplitude = np.clip(amplitude, 0.0, None)
        # range noise grows as the signal falls
        sigma = s.depth_noise * np.sqrt(s.reference_amplitude / np.maximum(amplitude, 1e-3))
        z = z + rng.normal(0.0, 1.0, z.shape) * np.minimum(sigma, s.max_depth_noise)
        # flying pixels: across a depth edge a pixel sees both surfaces and reports a mixture
        # (of surfaces only: where no light comes back nothing mixes in)
        near = np.where(hit, minimum_filter(np.where(hit, z, np.inf), 3), z)
        far = np.where(hit, maximum_filter(np.where(hit, z, -np.inf), 3), z)
        edge = hit & (far - near > s.edge_jump) & (rng.random(z.shape) < s.flying_fraction)
        z = np.where(edge, near + rng.random(z.shape) * (far - near), z)
        reported = z * self._ray_length  # the range the pixel reports
        valid = (
            hit
            & (amplitude >= s.min_amplitude)
            & (s.min_range < reported)
            & (reported < s.max_range)
        )
        depth = np.where(valid, z, 0.0).astype(np.float32)
        self._seq += 1
        return DepthImage(
            stamp=stamp,
            seq=self._seq,
            sensor=self.sensor,
            frame_id=self.frame_id,
            depth=depth,
            amplitude=amplitude.astype(np.float32),
        )

    def close(self) -> None:
        self._render.close()


class StereoCamera:
    """A rectified stereo pair: `capture(data)` -> StereoImages (left and right RGB)."""

    sensor = "stereo"
    frame_id = "stereo_left_optical"

    def __init__(
        self,
        model: mujoco.MjModel,
        T_base_left: np.ndarray,
        settings: StereoSettings | None = None,
    ) -> None:
        self.settings = settings or StereoSettings()
        if not self.settings.baseline > 0:
            raise SensorError("a stereo pair needs a positive baseline")
        self.T_base_cam = np.asarray(T_base_left, dtype=float)
        offset = np.eye(4)
        offset[0, 3] = self.settings.baseline
        self.T_base_right = self.T_base_cam @ offset
        self._render = _PinholeRenderer(model, self.settings.intrinsics)
        self._rng = np.random.default_rng(self.settings.seed)
        self._seq = 0

    def info(self, stamp: float = 0.0) -> CameraInfo:
        s = self.settings
        return _camera_info(
            self.sensor, self.frame_id, s.intrinsics, self.T_base_cam, stamp, s.baseline
        )

    def capture(
        self,
        data: mujoco.MjData,
        stamp: float | None = None,
        lock: _Lock | None = None,
    ) -> StereoImages:
        """Render both images of one instant; `stamp` defaults to the simulated time."""
        lock = lock or contextlib.nullcontext()
        stamp = float(data.time) if stamp is None else stamp
        self._render.update(data, lock)  # one instant for both images
        self._render.aim(self.T_base_cam)
        left = self._noisy(self._render.rgb())
        self._render.aim(self.T_base_right)
        right = self._noisy(self._render.rgb())
        self._seq += 1
        return StereoImages(
            stamp=stamp,
            seq=self._seq,
            sensor=self.sensor,
            frame_id=self.frame_id,
            left=left,
            right=right,
        )

    def _noisy(self, image: np.ndarray) -> np.ndarray:
        """The image with Gaussian sensor noise, worked in float32 (26 ms a 640x480 image
        against 57 ms in float64: the simulator shares the host with the planner)."""
        noisy = self._rng.standard_normal(image.shape, dtype=np.float32)
        noisy *= self.settings.image_noise
        noisy += image
        out: np.ndarray = np.clip(noisy, 0, 255, out=noisy).astype(np.uint8)
        return out

    def close(self) -> None:
        self._render.close()


@dataclass
class SensorRig:
    """The cameras on STAIR's mast, each with its own default rate."""

    tof: ToFCamera
    stereo: StereoCamera

    def infos(self, stamp: float = 0.0) -> list[CameraInfo]:
        return [self.tof.info(stamp), self.stereo.info(stamp)]

    def close(self) -> None:
        self.tof.close()
        self.stereo.close()


def default_rig(
    model: mujoco.MjModel,
    tof: ToFSettings | None = None,
    stereo: StereoSettings | None = None,
) -> SensorRig:
    """Both cameras on the mast behind and above the arm, looking down at the workspace."""
    return SensorRig(
        tof=ToFCamera(model, look_at(MAST_TOF_POSITION, LOOK_AT), tof),
        stereo=StereoCamera(model, look_at(MAST_STEREO_POSITION, LOOK_AT), stereo),
    )
