"""The snapshot command renders the cell to a PNG."""

from __future__ import annotations

import cv2
import numpy as np

from stair_grasp.simulator import snapshot


def test_snapshot_writes_a_picture_of_the_scene(tmp_path, capsys) -> None:
    out = tmp_path / "cell.png"
    assert snapshot.main([str(out), "--scene", "single", "--seed", "1", "--size", "160x120"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (120, 160, 3)
    assert np.std(image) > 10.0  # not a blank frame
    assert "wrote" in capsys.readouterr().out


def test_bad_joint_angles_are_refused(tmp_path, capsys) -> None:
    out = tmp_path / "x.png"
    assert snapshot.main([str(out), "--scene", "empty", "--joints", "0,1,2"]) == 2
    assert not out.exists()
    assert "7 angles" in capsys.readouterr().out
