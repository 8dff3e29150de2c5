"""A picture of a grasp: the hand's collision boxes drawn into a camera's image of the scene.

The hand (palm, proximal and distal links, conventions.md's boxes at the grasp's spread and
preshape) is drawn where the grasp puts it, and its approach as a line from the pre-grasp pose
(APPROACH_DISTANCE back along -z) to the palm. Everything is projected with the camera's
intrinsics and pose from the scene (OpenCV's pinhole model, no distortion: perception's images are
rectified); a point behind the camera is left out, with the edges that meet it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from stair_grasp.common.robot import model, params
from stair_grasp.schemas import CameraView, Grasp

#: A box's corner signs, and the 12 edges joining corners that differ in one sign.
_SIGNS = model.BOX_CORNER_SIGNS
_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if np.sum(_SIGNS[a] != _SIGNS[b]) == 1]
PALM_COLOUR = (40, 220, 255)  # BGR
FINGER_COLOUR = (60, 255, 60)
APPROACH_COLOUR = (255, 160, 40)


def hand_outline(palm_pose: np.ndarray, spread: float, preshape: float) -> list[np.ndarray]:
    """The hand's boxes as corner sets (8, 3) in `base`, palm first, for a palm pose (4, 4)."""
    poses, half = model.hand_boxes(spread, preshape)
    world = np.asarray(palm_pose, float) @ poses
    return [(_SIGNS * h) @ T[:3, :3].T + T[:3, 3] for T, h in zip(world, half, strict=True)]


def _project(view: CameraView, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) of points (N, 3) in `base`, and which lie in front of the camera."""
    T_cam_base = np.linalg.inv(np.asarray(view.T_base_cam, float))
    cam = points @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    pixels, _ = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), np.asarray(view.K, float), None)
    return pixels.reshape(-1, 2), cam[:, 2] > 1e-3


def draw_grasp(
    view: CameraView, palm_pose: np.ndarray, spread: float, preshape: float, label: str = ""
) -> np.ndarray:
    """The view's image (BGR, uint8) with the hand drawn at the grasp, and `label` in a corner.

    Raises ValueError when the view carries no image."""
    if view.image is None:
        raise ValueError(f"camera {view.name} sent no image")
    image = np.ascontiguousarray(view.image)
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR if image.ndim == 2 else cv2.COLOR_RGB2BGR)
    scale = max(1, round(canvas.shape[1] / 640))
    for k, corners in enumerate(hand_outline(palm_pose, spread, preshape)):
        colour = PALM_COLOUR if k == 0 else FINGER_COLOUR
        _draw_edges(canvas, view, corners, _EDGES, colour, scale)
    T = np.asarray(palm_pose, float)
    approach = np.array([T[:3, 3] - params.APPROACH_DISTANCE * T[:3, 2], T[:3, 3]])
    _draw_edges(canvas, view, approach, [(0, 1)], APPROACH_COLOUR, scale)
    if label:
        cv2.putText(canvas, label, (8, 20 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale,
                    (255, 255, 255), scale, cv2.LINE_AA)  # fmt: skip
    return canvas


def _draw_edges(
    canvas: np.ndarray,
    view: CameraView,
    points: np.ndarray,
    edges: Sequence[tuple[int, int]],
    colour: tuple[int, int, int],
    thickness: int,
) -> None:
    """Lines between the projections of points (N, 3) given by index pairs; an edge with an end
    behind the camera, or projected absurdly far out (next to its plane), is left out."""
    pixels, ahead = _project(view, points)
    for a, b in edges:
        if ahead[a] and ahead[b] and np.all(np.abs(pixels[[a, b]]) < 1e5):
            p, q = np.rint(pixels[[a, b]]).astype(int).tolist()
            cv2.line(canvas, tuple(p), tuple(q), colour, thickness, cv2.LINE_AA)


def best_view(cameras: Sequence[CameraView]) -> CameraView | None:
    """The camera view with the largest image (None: no view has one)."""
    sizes = [(v.image.size, k) for k, v in enumerate(cameras) if v.image is not None]
    return cameras[max(sizes)[1]] if sizes else None


def save_grasp_picture(
    path: Path, cameras: Sequence[CameraView], grasp: Grasp, label: str = ""
) -> bool:
    """Write a PNG of `grasp` (its palm pose in `base`) drawn into the best camera view; False
    when no view has an image. OSError when the file cannot be written."""
    view = best_view(cameras)
    if view is None:
        return False
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(grasp.palm_pose.quaternion).as_matrix()
    T[:3, 3] = grasp.palm_pose.position
    canvas = draw_grasp(view, T, grasp.spread, grasp.preshape, label)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), canvas):
        raise OSError(f"cannot write {path}")
    return True
