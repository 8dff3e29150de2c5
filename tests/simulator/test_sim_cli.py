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


def test_sim_reset_asks_the_running_simulator(router, tmp_path, capsys) -> None:
    from dataclasses import replace

    from stair_grasp.common.bus import Bus
    from stair_grasp.schemas import SimReset, SimStatus, keys

    asked: list[SimReset] = []

    def reset(req: SimReset) -> SimStatus:
        asked.append(req)
        return SimStatus(ok=req.seed != 13, reason="no such scene", objects=["block_0"])

    port = router.endpoint.rsplit(":", 1)[1]
    flags = ["--data-dir", str(tmp_path), "--bus-port", port]
    with Bus("simulator", replace(router, robot="wam1")) as sim:
        sim.serve(keys.SIM_RESET, SimReset, reset)
        assert cli.main(["sim", "reset", "--scene", "clutter", "--seed", "4", *flags]) == 0
        assert "block_0" in capsys.readouterr().out
        assert cli.main(["sim", "reset", "--seed", "13", *flags]) == 1
        assert "no such scene" in capsys.readouterr().out
    assert [(r.kind, r.seed) for r in asked] == [("clutter", 4), ("single", 13)]
    assert cli.main(["sim", "reset", "--timeout", "0.3", *flags]) == 2
