"""`stair-grasp sim ...` through the real command line."""

from __future__ import annotations

import cv2

from stair_grasp.deploy import cli
from stair_grasp.simulator import scenes


def test_sim_scene_writes_a_scene_that_loads(tmp_path, capsys) -> None:
    out = tmp_path / "clutter.json"
    assert cli.main(["sim", "scene", str(out), "--kind", "clutter", "--seed", "4"]) == 0
    assert scenes.load_scene(out) == scenes.clutter_scene(4)
    assert "objects" in capsys.readouterr().out


def test_sim_scene_refuses_unknown_classes(tmp_path, capsys) -> None:
    out = tmp_path / "x.json"
    assert cli.main(["sim", "scene", str(out), "--classes", "teapot"]) == 2
    assert not out.exists() and "unknown object class" in capsys.readouterr().out


def test_sim_snapshot_renders(tmp_path) -> None:
    out = tmp_path / "cell.png"
    assert cli.main(["sim", "snapshot", str(out), "--scene", "single", "--size", "96x64"]) == 0
    assert cv2.imread(str(out)).shape == (64, 96, 3)
