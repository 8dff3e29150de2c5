"""Sensor inputs: recent frames and camera info of each sensor, checked, aligned in time.

Frames come from the bus (`subscribe_sensors`), from a recorded directory (recording.py) or from
tests; all go into a FrameStore. `FrameStore.take()` returns the frames that can be fused now and
why each other sensor is missing: no frames, stopped, no or stale camera info (the extrinsic), a
bad frame (wrong size, NaNs), or out of sync with the newest frame. Bad frames are logged once
per reason, counted in health and skipped.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from stair_grasp.common.bus import Bus
from stair_grasp.common.health import HealthCounters
from stair_grasp.perception.errors import FrameError
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import CameraInfo, DepthImage, StereoImages, keys

log = logging.getLogger(__name__)

Frame = DepthImage | StereoImages

#: Bus topics of each sensor: (frame topic, frame type, info topic).
SENSOR_TOPICS: dict[str, tuple[str, type[Frame], str]] = {
    "tof": (keys.TOF_DEPTH, DepthImage, keys.TOF_INFO),
    "stereo": (keys.STEREO_IMAGES, StereoImages, keys.STEREO_INFO),
}


@dataclass(frozen=True)
class SensorFrame:
    """One sensor's frame with the camera info it is to be read with."""

    sensor: str
    info: CameraInfo
    frame: Frame


def check_frame(info: CameraInfo, frame: Frame) -> None:
    """Raise FrameError if the frame does not fit its camera info or holds non-finite values."""
    size = (info.height, info.width)
    arrays: dict[str, np.ndarray | None]
    if isinstance(frame, DepthImage):
        arrays = {"depth": frame.depth, "amplitude": frame.amplitude}
        if info.baseline > 0:
            raise FrameError(f"{info.sensor}: a depth frame with a stereo camera's info")
    else:
        arrays = {"left": frame.left, "right": frame.right}
        if not info.baseline > 0:
            raise FrameError(f"{info.sensor}: a stereo pair needs a camera info with a baseline")
    for name, a in arrays.items():
        if a is None:
            continue
        if a.shape[:2] != size:
            got, want = f"{a.shape[1]}x{a.shape[0]}", f"{size[1]}x{size[0]}"
            raise FrameError(f"{name} is {got}, its camera info says {want}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise FrameError(f"{name} holds NaN or infinity")
    if not (np.all(np.isfinite(info.K)) and np.all(np.isfinite(info.T_base_cam))):
        raise FrameError("camera info holds NaN or infinity")


@dataclass
class _Slot:
    info: CameraInfo | None = None
    info_time: float = -np.inf
    frame_time: float = -np.inf  # arrival of the latest frame, good or bad
    error: str = ""  # why the latest frame was refused
    unchecked: Frame | None = None  # the latest frame, come before any camera info
    frames: deque[Frame] = field(default_factory=deque)  # recent good frames, oldest first


class FrameStore:
    """Thread-safe recent frames and camera info per sensor; `wait()` wakes on each new frame.

    Times of arrival are the local monotonic clock (a sensor has stopped when nothing arrives);
    alignment compares the frames' own stamps, which the sensors take from one clock. Each sensor
    keeps its last `history` good frames, so a slow sensor's frame can still meet the frame of a
    fast one taken at the same moment.
    """

    def __init__(
        self, settings: PerceptionSettings, health: HealthCounters, history: int = 8
    ) -> None:
        self.settings = settings
        self.health = health
        self._slots = {name: _Slot(frames=deque(maxlen=history)) for name in settings.sensor_names}
        self._lock = threading.Lock()
        self._new = threading.Event()
        self._logged: set[tuple[str, str]] = set()

    def put_info(self, sensor: str, info: CameraInfo, now: float | None = None) -> None:
        if sensor not in self._slots:
            return
        with self._lock:
            slot = self._slots[sensor]
            slot.info, slot.info_time = info, time.monotonic() if now is None else now

    def put_frame(self, sensor: str, frame: Frame, now: float | None = None) -> None:
        if sensor not in self._slots:
            return
        with self._lock:
            slot = self._slots[sensor]
            slot.frame_time, slot.error, slot.unchecked = (
                time.monotonic() if now is None else now,
                "",
                frame,
            )
            if slot.info is not None:
                self._check(sensor, slot)
        self._new.set()

    def wait(self, timeout: float) -> bool:
        """Wait for a new frame; True if one came (and clear the flag)."""
        got = self._new.wait(timeout)
        self._new.clear()
        return got

    def count_bad(self, sensor: str, reason: str) -> None:
        """Count a frame found unusable, logging each reason once per sensor."""
        self.health.count(f"bad_frames/{sensor}")
        if (sensor, reason) not in self._logged:
            self._logged.add((sensor, reason))
            log.warning("skipping a bad %s frame: %s", sensor, reason)

    def _check(self, sensor: str, slot: _Slot) -> None:
        """Check the slot's unchecked frame against its info: keep it, or count, log, drop it."""
        assert slot.info is not None and slot.unchecked is not None
        frame, slot.unchecked = slot.unchecked, None
        try:
            check_frame(slot.info, frame)
        except FrameError as exc:
            slot.error = str(exc)
            self.count_bad(sensor, slot.error)
            return
        slot.frames.append(frame)

    def _state(self, slot: _Slot, now: float) -> str:
        """Why a sensor cannot be fused now ("" when it can)."""
        s = self.settings
        if slot.frame_time == -np.inf:
            return "no frames received"
        if now - slot.frame_time > s.sensor_timeout:
            return f"stopped: no frame for {now - slot.frame_time:.1f} s"
        if slot.error:
            return f"bad frame: {slot.error}"
        if slot.info is None:
            return "no camera info received"
        if now - slot.info_time > s.info_timeout:
            return f"stale extrinsic: camera info {now - slot.info_time:.1f} s old"
        return "" if slot.frames else "no good frame yet"

    def newest(self) -> dict[str, SensorFrame]:
        """Each sensor's newest good frame with its camera info (aligned or not)."""
        with self._lock:
            return {
                k: SensorFrame(k, slot.info, slot.frames[-1])
                for k, slot in self._slots.items()
                if slot.info is not None and slot.frames
            }

    def take(self, now: float | None = None) -> tuple[dict[str, SensorFrame], dict[str, str]]:
        """The frames to fuse now, and the reason each other sensor is missing.

        Of the usable sensors' latest frames, the reference is the one that most other sensors
        have a frame within `sync_tolerance` of (the newest among equals); each sensor gives
        its frame nearest in stamp to the reference.
        """
        now = time.monotonic() if now is None else now
        missing: dict[str, str] = {}
        usable: dict[str, tuple[CameraInfo, list[Frame]]] = {}
        with self._lock:
            for sensor, slot in self._slots.items():
                if slot.unchecked is not None and slot.info is not None:
                    self._check(sensor, slot)  # a frame may have come before its info
                why = self._state(slot, now)
                if why:
                    missing[sensor] = why
                else:
                    assert slot.info is not None
                    usable[sensor] = (slot.info, list(slot.frames))
        if not usable:
            return {}, missing
        best: dict[str, Frame] = {}
        best_key = (-1, -np.inf)
        for _, frames in usable.values():
            ref = frames[-1].stamp
            chosen = {}
            for sensor, (_, history) in usable.items():
                gaps = [abs(f.stamp - ref) for f in history]
                nearest = int(np.argmin(gaps))
                if gaps[nearest] <= self.settings.sync_tolerance:
                    chosen[sensor] = history[nearest]
            if (len(chosen), ref) > best_key:
                best, best_key = chosen, (len(chosen), ref)
        ready = {k: SensorFrame(k, usable[k][0], f) for k, f in best.items()}
        for sensor in usable.keys() - ready.keys():
            newest = usable[sensor][1][-1].stamp
            lag = abs(best_key[1] - newest)
            missing[sensor] = f"out of sync: {lag:.2f} s from the frames fused"
        return ready, missing


def subscribe_sensors(bus: Bus, store: FrameStore) -> None:
    """Feed the store from the sensor keys of DEVELOPERS.md (sensors/<name>/...)."""
    for sensor in store.settings.sensor_names:
        if sensor not in SENSOR_TOPICS:
            log.warning("no bus topics known for sensor %r; it will be reported missing", sensor)
            continue
        frame_topic, frame_type, info_topic = SENSOR_TOPICS[sensor]
        bus.subscribe(info_topic, CameraInfo, functools.partial(store.put_info, sensor))
        bus.subscribe(
            frame_topic, frame_type, functools.partial(store.put_frame, sensor), latest=True
        )
