"""The frame store: bad frames, missing or stale camera info, stopped sensors, time alignment;
and the settings."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.health import HealthCounters
from stair_grasp.perception.errors import FrameError, SettingsError
from stair_grasp.perception.inputs import FrameStore, check_frame
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import CameraInfo, DepthImage, StereoImages

K = np.array([[200.0, 0, 87.5], [0, 200.0, 71.5], [0, 0, 1]])


def _info(sensor: str, w: int, h: int, baseline: float = 0.0, T=None) -> CameraInfo:
    return CameraInfo(
        stamp=0.0,
        sensor=sensor,
        frame_id=f"{sensor}_optical",
        width=w,
        height=h,
        K=K,
        T_base_cam=np.eye(4) if T is None else T,
        baseline=baseline,
    )


def _tof(stamp: float, shape=(144, 176), value=1.0) -> DepthImage:
    d = np.full(shape, value, np.float32)
    return DepthImage(
        stamp=stamp, seq=1, sensor="tof", frame_id="tof_optical", depth=d, amplitude=d
    )


def _pair(stamp: float, shape=(48, 64)) -> StereoImages:
    im = np.zeros(shape, np.uint8)
    return StereoImages(stamp=stamp, seq=1, sensor="stereo", frame_id="l", left=im, right=im)


@pytest.fixture
def store() -> FrameStore:
    return FrameStore(PerceptionSettings(), HealthCounters("perception"))


def _feed(store: FrameStore, now: float, tof_stamp: float = 10.0, stereo_stamp: float = 10.0):
    store.put_info("tof", _info("tof", 176, 144), now)
    store.put_info("stereo", _info("stereo", 64, 48, baseline=0.12), now)
    store.put_frame("tof", _tof(tof_stamp), now)
    store.put_frame("stereo", _pair(stereo_stamp), now)


def test_good_frames_are_ready_together(store) -> None:
    _feed(store, now=100.0)
    ready, missing = store.take(now=100.1)
    assert set(ready) == {"tof", "stereo"} and missing == {}
    assert store.wait(0.0)  # a new frame came


def test_no_frames_is_reported_per_sensor(store) -> None:
    ready, missing = store.take(now=5.0)
    assert ready == {} and set(missing) == {"tof", "stereo"}
    assert "no frames" in missing["tof"]


def test_a_frame_of_the_wrong_size_is_counted_and_skipped(store) -> None:
    _feed(store, now=100.0)
    store.put_frame("tof", _tof(10.1, shape=(120, 160)), now=100.05)
    ready, missing = store.take(now=100.1)
    assert set(ready) == {"stereo"}
    assert "bad frame" in missing["tof"] and "160x120" in missing["tof"]
    assert store.health.counts()["bad_frames/tof"] == 1


def test_nan_depth_is_a_bad_frame(store) -> None:
    _feed(store, now=100.0)
    store.put_frame("tof", _tof(10.1, value=np.nan), now=100.05)
    _, missing = store.take(now=100.1)
    assert "NaN" in missing["tof"]


def test_a_frame_before_its_camera_info_waits_for_it(store) -> None:
    store.put_frame("tof", _tof(10.0), now=100.0)
    ready, missing = store.take(now=100.1)
    assert "no camera info" in missing["tof"] and "tof" not in ready
    store.put_info("tof", _info("tof", 176, 144), now=100.2)
    ready, _ = store.take(now=100.3)
    assert "tof" in ready


def test_a_stale_extrinsic_and_a_stopped_sensor_are_missing(store) -> None:
    s = store.settings
    _feed(store, now=100.0)
    store.put_frame("tof", _tof(10.0 + s.info_timeout), now=100.0 + s.info_timeout)
    store.put_frame("stereo", _pair(10.0 + s.info_timeout), now=100.0 + s.info_timeout)
    ready, missing = store.take(now=100.0 + s.info_timeout + 0.5)
    assert ready == {} and "stale extrinsic" in missing["tof"]
    _feed(store, now=200.0)
    ready, missing = store.take(now=200.0 + s.sensor_timeout + 0.1)
    assert ready == {} and "stopped" in missing["stereo"]


def test_frames_out_of_sync_are_not_fused(store) -> None:
    tol = store.settings.sync_tolerance
    _feed(store, now=100.0, tof_stamp=10.0 + 2 * tol, stereo_stamp=10.0)
    ready, missing = store.take(now=100.1)
    assert set(ready) == {"tof"} and "out of sync" in missing["stereo"]


def test_unknown_sensors_are_ignored(store) -> None:
    store.put_frame("lidar", _tof(1.0), now=1.0)
    assert "lidar" not in store.take(now=1.0)[0]


def test_check_frame_refuses_mixed_up_infos() -> None:
    with pytest.raises(FrameError):
        check_frame(_info("tof", 176, 144, baseline=0.12), _tof(0.0))
    with pytest.raises(FrameError):
        check_frame(_info("stereo", 64, 48), _pair(0.0))


def test_settings_from_toml_and_environment(tmp_path) -> None:
    toml = tmp_path / "p.toml"
    toml.write_text("[perception]\nvoxel_size = 0.01\nsensors = 'tof'\n")
    s = PerceptionSettings.load(
        {"STAIR_PERCEPTION_CONFIG": str(toml), "STAIR_PERCEPTION_NUM_DISPARITIES": "64"}
    )
    assert s.voxel_size == 0.01 and s.num_disparities == 64 and s.sensor_names == ("tof",)
    for bad in (
        {"STAIR_PERCEPTION_NUM_DISPARITIES": "50"},
        {"STAIR_PERCEPTION_VOXEL_SIZE": "fine"},
        {"STAIR_PERCEPTION_CONFIG": str(tmp_path / "none.toml")},
    ):
        with pytest.raises(SettingsError):
            PerceptionSettings.load(bad)
    toml.write_text("colour = 'red'\n")
    with pytest.raises(SettingsError):
        PerceptionSettings.load({"STAIR_PERCEPTION_CONFIG": str(toml)})


def test_a_late_slow_frame_meets_the_fast_frame_of_its_moment(store) -> None:
    store.put_info("tof", _info("tof", 176, 144), 100.0)
    store.put_info("stereo", _info("stereo", 64, 48, baseline=0.12), 100.0)
    tofs = [_tof(10.0 + 0.1 * i) for i in range(6)]
    for i, f in enumerate(tofs):
        store.put_frame("tof", f, 100.0 + 0.1 * i)
    store.put_frame("stereo", _pair(10.02), 100.6)  # rendered at 10.02, arrived 0.58 s later
    ready, missing = store.take(now=100.6)
    assert set(ready) == {"tof", "stereo"} and missing == {}
    assert ready["tof"].frame is tofs[0]  # the ToF frame of the pair's moment, not the newest
    store.put_frame("stereo", _pair(10.51), 100.65)  # a fresh pair: the newest ToF again
    ready, _ = store.take(now=100.7)
    assert ready["tof"].frame is tofs[-1]


def test_newest_gives_each_sensors_latest_good_frame(store) -> None:
    assert store.newest() == {}
    _feed(store, now=100.0, tof_stamp=10.0, stereo_stamp=10.0)
    late = _tof(12.0)
    store.put_frame("tof", late, now=100.1)
    newest = store.newest()
    assert newest["tof"].frame is late and newest["stereo"].frame.stamp == 10.0
