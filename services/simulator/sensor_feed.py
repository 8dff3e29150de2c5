"""Publishes the simulated cameras (sensors.py) on the bus at their rates, from one thread.

The cameras' renderers hold GL contexts, so the rig is made, used and closed on this thread; it
is made again when the world's model changes (a reset to a new scene). Each frame goes out with
its camera's CameraInfo; frames are stamped with wall-clock time, as a real driver's are.

The cameras share one trigger, as a hardware-synchronised rig's do: each fires on the multiples
of its period from one epoch (a late frame skips to the next multiple, keeping the phase), and
those due together render one copy of the world, taken under its lock, with one stamp.
Rendered one after the other from the live world, a slow renderer (the stereo pair takes longer
than a ToF period on a loaded laptop) left their stamps further apart than perception fuses,
and perception published ToF-only and stereo-only scenes by turns.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import mujoco

from stair_grasp.common.bus import Bus
from stair_grasp.schemas import CameraInfo, DepthImage, StereoImages, keys
from stair_grasp.simulator.sensors import SensorRig, default_rig
from stair_grasp.simulator.world import World

log = logging.getLogger(__name__)


def next_trigger(epoch: float, period: float, now: float) -> float:
    """The first multiple of `period` after `epoch` that is later than `now`: a camera that
    fired late keeps its phase, and cameras whose periods are multiples fire together."""
    return epoch + period * (math.floor((now - epoch) / period) + 1)


class SensorFeed:
    """A thread rendering the ToF camera and the stereo pair at tof_hz and stereo_hz (0: off)."""

    def __init__(self, world: World, bus: Bus, tof_hz: float, stereo_hz: float) -> None:
        self.world, self.bus = world, bus
        self.periods = {
            "tof": 1.0 / tof_hz if tof_hz > 0 else None,
            "stereo": 1.0 / stereo_hz if stereo_hz > 0 else None,
        }
        self._pub = {
            "tof": bus.publisher(keys.TOF_DEPTH, DepthImage, large=True),
            "tof_info": bus.publisher(keys.TOF_INFO, CameraInfo),
            "stereo": bus.publisher(keys.STEREO_IMAGES, StereoImages, large=True),
            "stereo_info": bus.publisher(keys.STEREO_INFO, CameraInfo),
        }
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sensors", daemon=True)

    def start(self) -> SensorFeed:
        if any(self.periods.values()):
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        rig: SensorRig | None = None
        model: mujoco.MjModel | None = None
        instant: mujoco.MjData | None = None  # the world as the cameras last saw it
        epoch = time.monotonic()  # every camera's frames fall on multiples of its period from here
        due = dict.fromkeys(self.periods, epoch)
        try:
            while not self._stop.is_set():
                if self.world.model is not model:
                    if rig is not None:
                        rig.close()
                    with self.world.lock:
                        model = self.world.model
                        rig = default_rig(model)
                        instant = mujoco.MjData(model)
                assert rig is not None and model is not None and instant is not None
                now = time.monotonic()
                ready = {n: p for n, p in self.periods.items() if p is not None and now >= due[n]}
                for name, period in ready.items():
                    due[name] = next_trigger(epoch, period, now)
                if ready:
                    self._capture(rig, model, instant, list(ready))
                waits = [due[n] for n, p in self.periods.items() if p is not None]
                self._stop.wait(max(0.0, min(waits) - time.monotonic()))
        except Exception:
            log.exception("the sensor feed stopped")
            self.bus.health.set_missing("sensors", "the sensor feed stopped; see the log")
        finally:
            if rig is not None:
                rig.close()

    def _capture(
        self, rig: SensorRig, model: mujoco.MjModel, instant: mujoco.MjData, names: list[str]
    ) -> None:
        """Copy the world into `instant` and render the cameras `names` from it, one stamp."""
        stamp = time.time()
        try:
            with _SameModel(self.world, model):
                mujoco.mj_copyData(instant, model, self.world.data)
        except _ModelChangedError:
            return  # a reset rebuilt the world: the next loop makes a new rig
        for name in names:
            if name == "tof":
                self._pub["tof"].put(rig.tof.capture(instant, stamp))
                self._pub["tof_info"].put(rig.tof.info(stamp))
            else:
                self._pub["stereo"].put(rig.stereo.capture(instant, stamp))
                self._pub["stereo_info"].put(rig.stereo.info(stamp))
            self.bus.health.count(f"frames/{name}")


class _ModelChangedError(Exception):
    """A reset replaced the world's model while a frame was being taken."""


class _SameModel:
    """The world's lock, refusing to be held once the world's model is not `model` any more."""

    def __init__(self, world: World, model: mujoco.MjModel) -> None:
        self.world, self.model = world, model

    def __enter__(self) -> None:
        self.world.lock.acquire()
        if self.world.model is not self.model:
            self.world.lock.release()
            raise _ModelChangedError

    def __exit__(self, *exc: object) -> None:
        self.world.lock.release()
