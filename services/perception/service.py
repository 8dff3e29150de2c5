"""The perception service: sensor frames from the bus (or a recorded directory) to the fused
Scene and PointCloud on the bus, at the sensors' rate, with health naming missing sensors.

    python -m stair_grasp.perception [--replay DIR [--loop] [--speed X]] [--record DIR]
    python -m stair_grasp.perception --scene FILE.npz|.pcd|.ply   (a fixed scene of your own)
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
import time
from pathlib import Path

import zenoh

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.process import configure_service_logging, stop_event_on_signals
from stair_grasp.common.scene_files import Bundle, SceneFileError, read_scene_file
from stair_grasp.perception.capture import bundle_to_scene
from stair_grasp.perception.errors import PerceptionError
from stair_grasp.perception.inputs import FrameStore, SensorFrame, subscribe_sensors
from stair_grasp.perception.pipeline import Pipeline
from stair_grasp.perception.recording import Recorder, replay
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import PointCloud, Scene, keys

log = logging.getLogger(__name__)

SERVICE = "perception"


class PerceptionService:
    """Fuses whatever sensors it has; `run(stop)` serves until `stop` is set."""

    def __init__(
        self,
        settings: PerceptionSettings,
        bus_config: BusConfig | None = None,
        record: Path | None = None,
    ) -> None:
        self.settings = settings
        self.bus = Bus(SERVICE, bus_config)
        self.store = FrameStore(settings, self.bus.health)
        self.pipeline = Pipeline(settings)
        self._recorder = Recorder(record) if record is not None else None
        self._recorded: dict[str, object] = {}
        self._last: dict[str, object] = {}  # the frames of the last scene
        self._counted_bad: dict[str, object] = {}  # the last frame counted bad, per sensor
        self._scene_pub = self.bus.publisher(keys.PERCEPTION_SCENE, Scene, large=True)
        self._cloud_pub = self.bus.publisher(keys.PERCEPTION_CLOUD, PointCloud, large=True)
        self._seq = 0
        self.bus.publish_health()

    def listen(self) -> None:
        """Take frames from the sensor keys of the bus."""
        subscribe_sensors(self.bus, self.store)

    def feed(self, f: SensorFrame) -> None:
        """Take one frame from elsewhere (a replay)."""
        self.store.put_info(f.sensor, f.info)
        self.store.put_frame(f.sensor, f.frame)

    def step(self) -> Scene | None:
        """Fuse and publish the current frames; None if no sensor has a usable frame."""
        health = self.bus.health
        frames, missing = self.store.take()
        for sensor in self.settings.sensor_names:
            if sensor in missing:
                health.set_missing(sensor, missing[sensor])
            else:
                health.clear_missing(sensor)
        if not frames or self._already_fused(frames):
            # nothing new to fuse yet (a fast sensor's frame waits for the slow one's): process
            # the newest frames now, so the scene is quick once its partner frame comes
            for f in self.store.newest().values():
                with contextlib.suppress(PerceptionError):  # counted when it is fused
                    self.pipeline.sensor_cloud(f)
            return None
        self._last = {k: f.frame for k, f in frames.items()}
        self._record(frames)
        t0 = time.perf_counter()
        try:
            scene, timings = self.pipeline.run(frames, list(missing), seq=self._seq + 1)
        except PerceptionError as exc:
            health.count("failed_scenes")
            log.debug("no scene from this frame set: %s", exc)
            scene = None
        for sensor, why in self.pipeline.failures.items():
            health.set_missing(sensor, f"bad frame: {why}")
            if self._counted_bad.get(sensor) is not frames[sensor].frame:  # once per frame
                self._counted_bad[sensor] = frames[sensor].frame
                self.store.count_bad(sensor, why)
        if scene is None:
            return None
        self.publish(scene)
        ms = {k: round(v * 1e3, 1) for k, v in timings.items()}
        total = 1e3 * (time.perf_counter() - t0)
        health.detail = f"last scene: {len(scene.points)} points in {total:.0f} ms {ms}"
        return scene

    def publish(self, scene: Scene) -> None:
        """Put a scene on perception/scene and its cloud on perception/cloud."""
        self._seq = scene.seq
        self._scene_pub.put(scene)
        self._cloud_pub.put(
            PointCloud(
                stamp=scene.stamp,
                seq=scene.seq,
                sensor="fused",
                frame_id="base",
                points=scene.points,
                viewpoints=scene.viewpoints,
            )
        )
        self.bus.health.count("scenes")

    def serve_file(
        self, bundle: Bundle, source: str, stop: threading.Event, period: float = 1.0
    ) -> None:
        """Publish the scene of a file (read_scene_file) every `period` until `stop`."""
        self.bus.health.state = "ok"
        for sensor in self.settings.sensor_names:
            self.bus.health.clear_missing(sensor)
        self.bus.health.detail = f"serving {source}: {len(bundle.points)} points"
        while not stop.is_set():
            self.publish(bundle_to_scene(bundle, self.settings, time.time(), self._seq + 1))
            stop.wait(period)

    def _already_fused(self, frames: dict[str, SensorFrame]) -> bool:
        """Whether these are exactly the frames of the last scene (nothing new to publish)."""
        last = self._last
        return frames.keys() == last.keys() and all(f.frame is last[k] for k, f in frames.items())

    def _record(self, frames: dict[str, SensorFrame]) -> None:
        if self._recorder is None:
            return
        for sensor, f in frames.items():
            if self._recorded.get(sensor) is not f.frame:
                self._recorder.write(f)
                self._recorded[sensor] = f.frame

    def run(self, stop: threading.Event) -> None:
        """Publish a scene on every new frame, at most `max_rate` per second."""
        self.bus.health.state = "ok"
        period = 1.0 / self.settings.max_rate
        last = 0.0
        while not stop.is_set():
            fresh = self.store.wait(timeout=0.25)  # without frames, still report what is missing
            if fresh:
                wait = last + period - time.monotonic()
                if wait > 0 and stop.wait(wait):
                    break
                last = time.monotonic()
            try:
                self.step()
            except Exception:  # a fault in one scene must not stop the service: log, count, go on
                log.exception("perception failed on a frame set")
                self.bus.health.count("internal_errors")

    def close(self) -> None:
        self.bus.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m stair_grasp.perception",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--replay", type=Path, metavar="DIR", help="a recorded directory of frames, not the bus"
    )
    p.add_argument("--loop", action="store_true", help="replay the directory again and again")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed factor (1)")
    p.add_argument(
        "--record", type=Path, metavar="DIR", help="write the frames used into this directory"
    )
    p.add_argument(
        "--scene", type=Path, metavar="FILE", help="publish this .npz, .pcd or .ply scene at 1 Hz"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    configure_service_logging()
    try:
        settings = PerceptionSettings.load()
        bundle = None if args.scene is None else read_scene_file(args.scene)
    except (PerceptionError, SceneFileError) as exc:
        log.error("%s", exc)
        return 2
    stop = stop_event_on_signals()
    bus_config = BusConfig.from_env()
    try:
        service = PerceptionService(settings, bus_config, record=args.record)
    except zenoh.ZError as exc:
        log.error("cannot reach the bus at %s: %s", bus_config.endpoint, exc)
        return 1
    try:
        if bundle is not None:
            service.serve_file(bundle, str(args.scene), stop)
            return 0
        if args.replay is None:
            service.listen()
        else:
            feeder = threading.Thread(
                target=_replay_safely,
                args=(service, args.replay, stop, args.speed, args.loop),
                name="replay",
                daemon=True,
            )
            feeder.start()
        log.info("perception running (sensors: %s)", ", ".join(settings.sensor_names))
        service.run(stop)
    finally:
        service.close()
    return 0


def _replay_safely(
    service: PerceptionService, directory: Path, stop: threading.Event, speed: float, loop: bool
) -> None:
    try:
        replay(directory, service.feed, stop, speed, loop)
    except PerceptionError as exc:
        log.error("replay of %s stopped: %s", directory, exc)
        service.bus.health.set_missing("replay", str(exc))
    log.info("replay of %s ended", directory)
