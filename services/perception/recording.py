"""Recorded directories of sensor frames: write what the sensors send, replay it later.

So that users can run perception on their own data, the layout is plain files:

    DIR/<sensor>/info.json        camera info: width, height, K (3x3), T_base_cam (4x4),
                                  baseline (m; > 0 for a stereo pair), frame_id
    DIR/<sensor>/<seq>.npz        one frame: `stamp` (s) and either `depth` (H, W) float32 metres,
                                  0 where missing, with optional `amplitude` (ToF), or `left`
                                  and `right` (H, W[, 3]) uint8 rectified images (stereo)

`read_recording(DIR)` yields SensorFrames in stamp order across sensors.
"""

from __future__ import annotations

import json
import threading
import time
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from stair_grasp.perception.errors import RecordingError
from stair_grasp.perception.inputs import Frame, SensorFrame
from stair_grasp.schemas import CameraInfo, DepthImage, StereoImages

INFO_FILE = "info.json"


def info_to_json(info: CameraInfo) -> dict[str, object]:
    return {
        "sensor": info.sensor,
        "frame_id": info.frame_id,
        "width": info.width,
        "height": info.height,
        "K": info.K.tolist(),
        "T_base_cam": info.T_base_cam.tolist(),
        "baseline": info.baseline,
    }


def info_from_json(d: dict[str, object], sensor: str, stamp: float = 0.0) -> CameraInfo:
    try:
        return CameraInfo(
            stamp=stamp,
            sensor=str(d.get("sensor", sensor)),
            frame_id=str(d.get("frame_id", f"{sensor}_optical")),
            width=int(d["width"]),  # type: ignore[call-overload]
            height=int(d["height"]),  # type: ignore[call-overload]
            K=np.asarray(d["K"], dtype=np.float64).reshape(3, 3),
            T_base_cam=np.asarray(d["T_base_cam"], dtype=np.float64).reshape(4, 4),
            baseline=float(d.get("baseline", 0.0)),  # type: ignore[arg-type]
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{sensor}/{INFO_FILE}: {exc}") from None


class Recorder:
    """Writes frames into a recorded directory (camera info once per sensor and change)."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self._infos: dict[str, dict[str, object]] = {}

    def write(self, f: SensorFrame) -> Path:
        folder = self.directory / f.sensor
        folder.mkdir(parents=True, exist_ok=True)
        info = info_to_json(f.info)
        if self._infos.get(f.sensor) != info:
            (folder / INFO_FILE).write_text(json.dumps(info, indent=1))
            self._infos[f.sensor] = info
        frame = f.frame
        arrays: dict[str, np.ndarray] = {"stamp": np.array(frame.stamp, dtype=np.float64)}
        if isinstance(frame, DepthImage):
            arrays["depth"] = frame.depth
            if frame.amplitude is not None:
                arrays["amplitude"] = frame.amplitude
        else:
            arrays["left"], arrays["right"] = frame.left, frame.right
        path = folder / f"{frame.seq:08d}.npz"
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
        return path


def _read_frame(path: Path, sensor: str, seq: int) -> Frame:
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise RecordingError(f"{path}: not a readable .npz frame: {exc}") from None
    stamp = float(a.get("stamp", seq))
    frame_id = f"{sensor}_optical"
    try:
        if "depth" in a:
            depth = np.nan_to_num(a["depth"].astype(np.float32), nan=0.0, posinf=0.0)
            amp = a.get("amplitude")
            amp = None if amp is None else np.nan_to_num(amp.astype(np.float32))
            return DepthImage(
                stamp=stamp, seq=seq, sensor=sensor, frame_id=frame_id, depth=depth, amplitude=amp
            )
        if "left" in a and "right" in a:
            return StereoImages(
                stamp=stamp,
                seq=seq,
                sensor=sensor,
                frame_id=frame_id,
                left=a["left"],
                right=a["right"],
            )
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: {exc}") from None
    raise RecordingError(f"{path}: holds neither `depth` nor `left` and `right`")


def _stamp(path: Path, seq: int) -> float:
    try:
        with np.load(path, allow_pickle=False) as z:
            return float(z["stamp"]) if "stamp" in z.files else float(seq)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise RecordingError(f"{path}: not a readable .npz frame: {exc}") from None


def replay(
    directory: str | Path,
    put: Callable[[SensorFrame], None],
    stop: threading.Event,
    speed: float = 1.0,
    loop: bool = False,
) -> None:
    """Hand each recorded frame to `put` at its recorded pace (times `speed`) until `stop`."""
    while not stop.is_set():
        start_wall, start_stamp = time.monotonic(), None
        for f in read_recording(directory):
            start_stamp = f.frame.stamp if start_stamp is None else start_stamp
            delay = (f.frame.stamp - start_stamp) / speed - (time.monotonic() - start_wall)
            if delay > 0 and stop.wait(delay):
                return
            put(f)
        if not loop:
            return


def read_recording(directory: str | Path) -> Iterator[SensorFrame]:
    """Every frame of a recorded directory, in stamp order, with its sensor's camera info."""
    root = Path(directory)
    if not root.is_dir():
        raise RecordingError(f"{root}: not a directory")
    entries: list[tuple[float, str, Path, int]] = []
    infos: dict[str, CameraInfo] = {}
    for folder in sorted(p for p in root.iterdir() if (p / INFO_FILE).is_file()):
        try:
            raw = json.loads((folder / INFO_FILE).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RecordingError(f"{folder / INFO_FILE}: {exc}") from None
        infos[folder.name] = info_from_json(raw, folder.name)
        for i, path in enumerate(sorted(folder.glob("*.npz"))):
            seq = int(path.stem) if path.stem.isdigit() else i
            entries.append((_stamp(path, seq), folder.name, path, seq))
    if not entries:
        raise RecordingError(f"{root}: no <sensor>/{INFO_FILE} with frames in it")
    for _, sensor, path, seq in sorted(entries):
        yield SensorFrame(sensor, infos[sensor], _read_frame(path, sensor, seq))
