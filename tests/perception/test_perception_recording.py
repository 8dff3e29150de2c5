"""Recorded directories and captured bundles replay to the same cloud."""

from __future__ import annotations

import argparse
import json
import threading

import numpy as np
import pytest

from stair_grasp.common.scene_files import read_bundle, write_bundle
from stair_grasp.perception import cli
from stair_grasp.perception.capture import bundle_to_scene, perceive_recording, scene_to_bundle
from stair_grasp.perception.errors import RecordingError
from stair_grasp.perception.pipeline import Pipeline
from stair_grasp.perception.recording import Recorder, read_recording, replay
from stair_grasp.perception.settings import PerceptionSettings


@pytest.fixture(scope="module")
def live(sim):
    scene, _ = Pipeline(PerceptionSettings()).run(sim.frames, [])
    return scene


@pytest.fixture
def recording(sim, tmp_path):
    rec = Recorder(tmp_path / "rec")
    for f in sim.frames.values():
        rec.write(f)
    return tmp_path / "rec"


def test_a_recorded_directory_replays_to_the_same_cloud(sim, live, recording) -> None:
    frames = {f.sensor: f for f in read_recording(recording)}
    assert [f.frame.stamp for f in read_recording(recording)] == [100.0, 100.02]
    for name, f in frames.items():
        np.testing.assert_allclose(f.info.K, sim.frames[name].info.K)
        np.testing.assert_allclose(f.info.T_base_cam, sim.frames[name].info.T_base_cam)
    again, _ = Pipeline(PerceptionSettings()).run(frames, [])
    np.testing.assert_array_equal(again.points, live.points)
    np.testing.assert_array_equal(again.table_plane, live.table_plane)
    offline = perceive_recording(recording, PerceptionSettings())
    np.testing.assert_array_equal(offline.points, live.points)


def test_a_captured_bundle_replays_to_the_same_scene(live, tmp_path) -> None:
    path = write_bundle(tmp_path / "scene.npz", scene_to_bundle(live))
    again = bundle_to_scene(read_bundle(path), PerceptionSettings(), stamp=1.0)
    np.testing.assert_array_equal(again.points, live.points)
    np.testing.assert_array_equal(again.viewpoints, live.viewpoints)
    np.testing.assert_allclose(again.table_plane, live.table_plane, atol=1e-4)
    assert [c.name for c in again.cameras] == [c.name for c in live.cameras]
    for got, want in zip(again.cameras, live.cameras, strict=True):
        np.testing.assert_array_equal(got.K, want.K)
        np.testing.assert_array_equal(got.T_base_cam, want.T_base_cam)
        np.testing.assert_array_equal(got.depth, want.depth)
        np.testing.assert_array_equal(got.image, want.image)


def test_capture_command_perceives_a_recording_offline(live, recording, tmp_path, capsys) -> None:
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    out = tmp_path / "out.npz"
    args = parser.parse_args(["capture", str(out), "--replay", str(recording)])
    assert args.func(args) == cli.EXIT_OK
    assert "points" in capsys.readouterr().out
    np.testing.assert_array_equal(read_bundle(out).points, live.points)
    bad = parser.parse_args(["capture", str(tmp_path / "x.npz"), "--replay", str(tmp_path)])
    assert bad.func(bad) == cli.EXIT_BAD_INPUT
    wrong = parser.parse_args(["capture", str(tmp_path / "x.pcd"), "--replay", str(recording)])
    assert wrong.func(wrong) == cli.EXIT_BAD_INPUT


def test_replay_paces_frames_and_stops(recording) -> None:
    got = []
    replay(recording, got.append, threading.Event(), speed=10.0)
    assert [f.sensor for f in got] == ["tof", "stereo"]
    stop = threading.Event()
    stop.set()
    got.clear()
    replay(recording, got.append, stop, loop=True)
    assert got == []


def test_bad_recordings_are_recording_errors(recording, tmp_path) -> None:
    with pytest.raises(RecordingError):
        list(read_recording(tmp_path / "nowhere"))
    with pytest.raises(RecordingError):
        list(read_recording(tmp_path))  # no <sensor>/info.json below
    (recording / "tof" / "00000009.npz").write_bytes(b"junk")
    with pytest.raises(RecordingError):
        list(read_recording(recording))
    (recording / "tof" / "00000009.npz").unlink()
    info = json.loads((recording / "tof" / "info.json").read_text())
    del info["K"]
    (recording / "tof" / "info.json").write_text(json.dumps(info))
    with pytest.raises(RecordingError):
        list(read_recording(recording))
