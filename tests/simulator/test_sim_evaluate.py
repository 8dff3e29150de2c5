"""Evaluating a grasp file on a scene file with the lift tester."""

from __future__ import annotations

import json

import pytest

from stair_grasp.simulator import evaluate, objects, physics, scenes, shapes
from stair_grasp.simulator.errors import SceneError
from stair_grasp.simulator.scenes import PlacedObject, Scene

HALF = (0.03, 0.03, 0.05)


def _files(tmp_path, grasps: list[dict]) -> tuple[str, str]:
    blk = objects.ObjectSpec("block", "block", (shapes.box(HALF),), 0.2, 0.6, (0.7, 0.5, 0.3, 1))
    z = physics.TABLE_TOP_Z + HALF[2] + 0.001
    scene = scenes.settle_scene(Scene((PlacedObject(blk, (0.55, 0.0, z), (0, 0, 0, 1)),)))
    scenes.save_scene(scene, tmp_path / "scene.json")
    (tmp_path / "grasps.json").write_text(json.dumps({"frame_id": "base", "grasps": grasps}))
    return str(tmp_path / "scene.json"), str(tmp_path / "grasps.json")


def _grasp(x: float) -> dict:
    z = physics.TABLE_TOP_Z + 2 * HALF[2] + 0.03
    pose = {"position": [x, 0.0, z], "quaternion": [0.0, 1.0, 0.0, 0.0]}
    return {"rank": 1, "score": 0.9, "palm_pose": pose, "spread": 0.0, "preshape": 0.6}


def test_grasps_of_a_plan_are_tried_on_the_scene(tmp_path, capsys) -> None:
    scene, grasps = _files(tmp_path, [_grasp(0.55), _grasp(0.60)])
    assert evaluate.main([scene, grasps, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["results"]
    assert [r["success"] for r in rows] == [True, False]
    assert rows[0]["object"] == "block"


def test_a_version_2_grasp_s_descent_is_taken_and_a_negative_one_refused(tmp_path, capsys) -> None:
    scene, grasps = _files(tmp_path, [{**_grasp(0.55), "descent": 0.01}])
    assert evaluate.main([scene, grasps, "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["results"]) == 1
    scene, grasps = _files(tmp_path, [{**_grasp(0.55), "descent": -0.01}])
    assert evaluate.main([scene, grasps]) == 2
    assert "descent must be in" in capsys.readouterr().out


def test_bad_grasp_files_are_refused(tmp_path, capsys) -> None:
    scene, grasps = _files(tmp_path, [{"palm_pose": {"position": [0, 0, 0]}}])
    assert evaluate.main([scene, grasps]) == 2
    assert "bad grasp" in capsys.readouterr().out
    (tmp_path / "q.json").write_text(
        json.dumps(
            {
                "grasps": [
                    {
                        "palm_pose": {"position": [0, 0, 0], "quaternion": [0, 0, 0, 2]},
                        "spread": 0,
                        "preshape": 0,
                    }
                ]
            }
        )
    )
    with pytest.raises(SceneError, match="unit"):
        evaluate.read_grasps(tmp_path / "q.json")
    with pytest.raises(SceneError, match="frame 'base'"):
        (tmp_path / "f.json").write_text(json.dumps({"frame_id": "camera", "grasps": []}))
        evaluate.read_grasps(tmp_path / "f.json")
