"""How a grasp and a lift are judged: blocked fingers, the weight in the hand, the grasp point,
points on the table."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.api.verify import (
    GRASP_DEPTH,
    blocked_fingers,
    grasp_point,
    held_mass,
    holds_object,
    table_points_near,
)
from stair_grasp.common.robot import model, params
from stair_grasp.schemas import ArmState, Grasp, Pose, Scene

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
    assert not holds_object(np.array([1.0, CLOSED, CLOSED, 0.0]), 0.15, least=2)
    assert holds_object(np.array([1.0, 1.2, 1.1, np.pi]), 0.15, least=2)
    assert holds_object(np.array([1.0, CLOSED, CLOSED, 0.0]), 0.15, least=1)


def _state(positions: np.ndarray, torques: np.ndarray, hand: np.ndarray) -> ArmState:
    zero = np.zeros(7)
    return ArmState(
        stamp=0.0,
        seq=0,
        positions=positions,
        velocities=zero,
        torques=torques,
        hand=hand,
        mode="hold",
    )


def test_the_weight_in_the_hand_is_read_from_the_averaged_torques() -> None:
    q = np.array([0.0, 1.2, 0.0, 1.5, 0.0, 0.4, 0.0])
    hand = np.array([1.2, 1.2, 1.2, 0.0])
    tau = np.array([0.0, 2.0, 0.0, 1.0, 0.0, 0.1, 0.0])
    ripple = np.array([0.0, 0.3, 0.0, -0.2, 0.0, 0.05, 0.0])
    states = [_state(q, tau + ripple, hand), _state(q, tau - ripple, hand)]
    assert held_mass(states) == pytest.approx(model.held_mass(q, hand, tau, GRASP_DEPTH))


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
