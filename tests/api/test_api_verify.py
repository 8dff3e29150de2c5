"""How a grasp and a lift are judged: blocked fingers, the grasp point, points in the lifted
hand and on the table."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.api.verify import (
    GRASP_DEPTH,
    blocked_fingers,
    grasp_point,
    holds_object,
    points_in_hand,
    table_points_near,
)
from stair_grasp.common.robot import model, params
from stair_grasp.schemas import Grasp, Pose, Scene

CLOSED = params.PROXIMAL_RANGE[1]


def _grasp(position: list[float], quaternion: list[float]) -> Grasp:
    pose = Pose(position=np.array(position), quaternion=np.array(quaternion))
    return Grasp(rank=1, score=0.9, palm_pose=pose, spread=0.0, preshape=0.5)


def _scene(points: np.ndarray, plane: list[float] | None = (0.0, 0.0, 1.0, 0.0)) -> Scene:  # type: ignore[assignment]
    return Scene(
        stamp=1.0,
        seq=1,
        points=points.astype(np.float32),
        table_plane=None if plane is None else np.array(plane),
    )


def test_fingers_that_stall_early_are_blocked() -> None:
    assert blocked_fingers(np.array([CLOSED, CLOSED, CLOSED, 0.0]), 0.15) == 0
    assert blocked_fingers(np.array([1.0, CLOSED - 0.05, 1.1, 0.0]), 0.15) == 2
    assert not holds_object(np.array([1.0, CLOSED, CLOSED, 0.0]), 0.15)
    assert holds_object(np.array([1.0, 1.2, 1.1, np.pi]), 0.15)
    assert holds_object(np.array([1.0, CLOSED, CLOSED, 0.0]), 0.15, least=1)


#: An arm pose whose palm points down, 0.11 m above the base.
Q_DOWN = np.array([0.0, 0.6, 0.0, 1.6, 0.0, 0.9, 0.0])


def _hand_surface(hand: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """Points on the faces of the hand's links (palm frame) at `hand` ([F1, F2, F3, spread]),
    the distal links coupled, with Gaussian `noise`."""
    q = model.hand_configuration(hand[3], hand[0])
    q[[1, 4, 6]] = hand[:3]
    q[[2, 5, 7]] = np.minimum(params.DISTAL_COUPLING * hand[:3], params.DISTAL_RANGE[1])
    poses, half = model.hand_boxes_at(q)
    faces = []
    for pose, h in zip(poses, half, strict=True):
        u = rng.uniform(-1.0, 1.0, (300, 3))
        axis = rng.integers(0, 3, 300)
        u[np.arange(300), axis] = np.sign(u[np.arange(300), axis])
        faces.append((u * h) @ pose[:3, :3].T + pose[:3, 3])
    pts = np.concatenate(faces)
    return pts + rng.normal(0.0, noise, pts.shape)


def _in_base(points_palm: np.ndarray) -> np.ndarray:
    palm = model.fk_palm(model.arm_model(), Q_DOWN)
    return points_palm @ palm.rotation.T + palm.translation


def test_points_between_the_fingers_are_counted_the_hands_own_are_not() -> None:
    rng = np.random.default_rng(1)
    holding = np.array([1.1, 1.1, 1.1, 0.0])
    obj = rng.uniform([-0.02, -0.02, 0.03], [0.02, 0.02, 0.07], (200, 3))  # between the fingers
    hand = _hand_surface(holding, rng, noise=0.003)
    lifted = _scene(_in_base(np.r_[hand, obj]), [0.0, 0.0, 1.0, 0.3])  # table 0.3 m below
    assert points_in_hand(lifted, Q_DOWN, holding, 0.01, 0.03) == pytest.approx(200, abs=20)
    assert points_in_hand(_scene(_in_base(hand)), Q_DOWN, holding, 0.01, 0.03) == 0
    # fingers that closed fully on nothing, their distal links curled beyond coupled
    empty = np.array([CLOSED, CLOSED, CLOSED, 0.0])
    assert (
        points_in_hand(
            _scene(_in_base(_hand_surface(empty, rng, 0.003))), Q_DOWN, empty, 0.01, 0.03
        )
        == 0
    )


def test_points_in_hand_leave_out_the_table_and_what_lies_beside_the_hand() -> None:
    rng = np.random.default_rng(2)
    holding = np.array([1.1, 1.1, 1.1, 0.0])
    obj = rng.uniform([-0.02, -0.02, 0.03], [0.02, 0.02, 0.07], (200, 3))
    beside = obj + np.array([0.0, 0.3, 0.0])  # a neighbour 0.3 m to the side
    base = _in_base(np.r_[obj, beside])
    assert points_in_hand(_scene(base, [0.0, 0.0, 1.0, 1.0]), Q_DOWN, holding, 0.01, 0.03) == 200
    # a table that the points lie on (less than 3 cm above it): none of them are held
    top = float(base[:200, 2].max())
    assert (
        points_in_hand(_scene(base, [0.0, 0.0, 1.0, -top + 0.02]), Q_DOWN, holding, 0.01, 0.03) == 0
    )


def test_grasp_point_lies_along_the_approach() -> None:
    down = _grasp([0.6, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0])  # 180° about x: palm +z points down
    np.testing.assert_allclose(grasp_point(down), [0.6, 0.0, 0.3 - GRASP_DEPTH], atol=1e-12)
    side = _grasp([0.6, 0.0, 0.1], [0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)])  # +z along base +x
    np.testing.assert_allclose(grasp_point(side), [0.6 + GRASP_DEPTH, 0.0, 0.1], atol=1e-12)


def test_points_near_on_the_table_are_counted() -> None:
    rng = np.random.default_rng(0)
    obj = rng.uniform([0.58, -0.02, 0.0], [0.62, 0.02, 0.08], (200, 3))
    far = rng.uniform([0.2, 0.3, 0.0], [0.3, 0.4, 0.08], (100, 3))
    table = np.c_[rng.uniform(0.3, 0.9, (300, 2)), np.zeros(300)]
    lifted = obj + np.array([0.0, 0.0, 0.2])
    center = np.array([0.6, 0.0, 0.05])
    n_obj = int(np.count_nonzero(obj[:, 2] > 0.01))
    assert table_points_near(_scene(np.r_[obj, far, table]), center, 0.06, 0.1) == n_obj
    assert table_points_near(_scene(np.r_[lifted, far, table]), center, 0.06, 0.1) == 0
    # a tilted table: heights are measured along its normal
    tilt = np.deg2rad(10)
    normal = [0.0, -np.sin(tilt), np.cos(tilt)]
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    tilted = _scene(np.r_[obj, table] @ rot.T, [*normal, 0.0])
    assert table_points_near(tilted, rot @ center, 0.06, 0.1) == n_obj


def test_no_table_plane_is_an_error() -> None:
    with pytest.raises(ValueError, match="table plane"):
        table_points_near(_scene(np.zeros((3, 3)), None), np.zeros(3), 0.1, 0.1)
