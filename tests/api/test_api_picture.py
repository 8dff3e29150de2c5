"""The picture of a grasp: the hand's boxes projected into a camera's image."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from stair_grasp.api.picture import best_view, draw_grasp, hand_outline, save_grasp_picture
from stair_grasp.common.robot import model
from stair_grasp.schemas import CameraView, Grasp, Pose

#: A camera 1 m above (0.6, 0, 0) looking straight down, +x of its image along +x of `base`.
T_BASE_CAM = np.array(
    [[1.0, 0.0, 0.0, 0.6], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 0.0, 1.0]]
)
K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
#: The palm 12 cm above the table under the camera, approaching straight down.
PALM_DOWN = np.array(
    [[1.0, 0.0, 0.0, 0.6], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.12], [0.0, 0.0, 0.0, 1.0]]
)


def view(image: np.ndarray | None, name: str = "stereo") -> CameraView:
    return CameraView(name=name, K=K, T_base_cam=T_BASE_CAM, image=image)


def grasp(pose: np.ndarray) -> Grasp:
    quaternion = np.array([1.0, 0.0, 0.0, 0.0])  # PALM_DOWN's rotation: pi about x
    return Grasp(rank=1, score=0.9, palm_pose=Pose(position=pose[:3, 3], quaternion=quaternion),
                 spread=0.0, preshape=0.6, joints=None)  # fmt: skip


def test_the_outline_is_the_hand_models_boxes_moved_to_the_palm() -> None:
    poses, half = model.hand_boxes(0.3, 0.6)
    outline = hand_outline(PALM_DOWN, 0.3, 0.6)
    assert len(outline) == len(poses) == 7
    for corners, T in zip(outline, PALM_DOWN @ poses, strict=True):
        assert corners.shape == (8, 3)
        np.testing.assert_allclose(corners.mean(axis=0), T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(np.ptp(outline[0], axis=0), 2 * np.abs(half[0]), atol=1e-12)


def test_the_hand_is_drawn_where_the_camera_sees_the_palm() -> None:
    image = np.zeros((120, 160, 3), np.uint8)
    canvas = draw_grasp(view(image), PALM_DOWN, 0.0, 0.6)
    assert canvas.shape == (120, 160, 3) and not image.any()  # the scene's image is untouched
    drawn = np.argwhere(canvas.any(axis=2))
    # The palm's centre projects to the image centre; the 12 x 9 cm palm box, 0.88 m away,
    # spans about +-10 px around it, the fingers farther.
    assert np.abs(drawn.mean(axis=0) - [60, 80]).max() < 8
    assert drawn[:, 0].min() < 50 and drawn[:, 0].max() > 70
    blue, _, red = np.moveaxis(canvas[45:75, 65:95].astype(int), 2, 0)
    assert ((red > 150) & (red > 2 * blue)).any()  # the palm's colour (BGR 40, 220, 255) is there


def test_a_hand_behind_the_camera_draws_nothing_and_a_grey_image_works() -> None:
    behind = PALM_DOWN.copy()
    behind[2, 3] = 1.5
    canvas = draw_grasp(view(np.zeros((120, 160), np.uint8), "tof"), behind, 0.0, 0.6)
    assert canvas.shape == (120, 160, 3) and not canvas.any()
    with pytest.raises(ValueError, match="no image"):
        draw_grasp(view(None), PALM_DOWN, 0.0, 0.6)


def test_the_largest_image_is_drawn_into_and_written(tmp_path: Path) -> None:
    small, large = view(np.zeros((30, 40, 3), np.uint8)), view(np.zeros((120, 160, 3), np.uint8))
    assert best_view([small, view(None), large]) is large
    assert best_view([view(None)]) is None
    path = tmp_path / "pictures" / "seed-3.png"
    assert not save_grasp_picture(path, [view(None)], grasp(PALM_DOWN))
    assert not path.exists()
    assert save_grasp_picture(path, [small, large], grasp(PALM_DOWN), "seed 3")
    written = cv2.imread(str(path))
    assert written.shape == (120, 160, 3) and written.any()
