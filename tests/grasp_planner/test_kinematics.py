"""Closed-form WAM IK, checked against Pinocchio's forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import kinematics


@pytest.fixture(scope="module")
def arm():
    arm = model.arm_model()
    return arm, arm.createData()


def palm_poses(arm, qs: np.ndarray) -> np.ndarray:
    a, data = arm
    return np.array([model.fk_palm(a, q, data).homogeneous for q in qs])


def fk_error(arm, qs: np.ndarray, target: np.ndarray) -> float:
    return max(np.abs(palm_poses(arm, qs) - target).max(), 0.0) if len(qs) else 0.0


def test_random_configurations_round_trip(arm) -> None:
    rng = np.random.default_rng(10)
    qs = rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (100, 7))
    targets = palm_poses(arm, qs)
    # One J3 sample per target: its own J3 (batched by giving every target the same samples).
    q, valid = kinematics.ik_palm(targets, qs[:, 2])
    assert q.shape == (100, 100 * kinematics.BRANCHES, 7)
    for i in range(len(qs)):
        own = slice(i * kinematics.BRANCHES, (i + 1) * kinematics.BRANCHES)
        sols = q[i, own][valid[i, own]]
        assert len(sols) >= 1
        assert np.min(np.abs(sols - qs[i]).max(axis=1)) < 1e-6  # the original is among them
        assert fk_error(arm, sols, targets[i]) < 1e-6
        assert np.all(sols >= params.WAM_LOWER) and np.all(sols <= params.WAM_UPPER)


def test_every_valid_solution_reaches_the_target(arm) -> None:
    rng = np.random.default_rng(11)
    qs = rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (20, 7))
    targets = palm_poses(arm, qs)
    q, valid = kinematics.ik_palm(targets)
    assert valid.any(axis=1).all()
    for i in range(len(qs)):
        assert fk_error(arm, q[i][valid[i]], targets[i]) < 1e-6


def test_singular_wrist_and_shoulder(arm) -> None:
    # q6 = 0 (J5 and J7 aligned) and an upright arm (wrist centre on the J1 axis).
    qs = np.array(
        [
            [0.3, 0.5, -0.2, 1.0, 0.4, 0.0, -0.7],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.2],
        ]
    )
    targets = palm_poses(arm, qs)
    q, valid = kinematics.ik_palm(targets, np.array([-0.2, 0.0, 0.0]))
    for i in range(len(qs)):
        sols = q[i][valid[i]]
        assert len(sols) >= 1
        assert fk_error(arm, sols, targets[i]) < 1e-6


def test_unreachable_targets_have_no_solution() -> None:
    far = np.eye(4)
    far[:3, 3] = [1.5, 0.0, 0.3]  # beyond the arm's reach (about 1.03 m to the palm)
    inside = np.eye(4)  # the palm at the shoulder centre
    _, valid = kinematics.ik_palm(np.stack([far, inside]))
    assert not valid.any()


def test_joint_limits_filter_solutions(arm) -> None:
    # Straight up needs J4 = 0; the mirrored elbow (J4 < -0.9) must not appear.
    target = palm_poses(arm, np.zeros((1, 7)))
    q, valid = kinematics.ik_palm(target)
    sols = q[0][valid[0]]
    assert np.all(sols[:, 3] >= params.WAM_LOWER[3])
    assert np.all(sols <= params.WAM_UPPER + 1e-12)


def test_configurations_at_the_joint_limits(arm) -> None:
    qs = np.array(
        [
            params.WAM_UPPER,
            params.WAM_LOWER,
            np.where([1, 0, 1, 0, 1, 0, 1], params.WAM_UPPER, params.WAM_LOWER),
        ]
    )
    targets = palm_poses(arm, qs)
    q, valid = kinematics.ik_palm(targets, qs[:, 2])
    for i in range(len(qs)):
        own = slice(i * kinematics.BRANCHES, (i + 1) * kinematics.BRANCHES)
        sols = q[i, own][valid[i, own]]
        assert np.min(np.abs(sols - qs[i]).max(axis=1)) < 1e-6
        assert np.all(sols >= params.WAM_LOWER) and np.all(sols <= params.WAM_UPPER)


def test_choose_solution(arm) -> None:
    rng = np.random.default_rng(12)
    qs = rng.uniform(params.WAM_LOWER * 0.8, params.WAM_UPPER * 0.8, (5, 7))
    targets = palm_poses(arm, qs)
    q, valid = kinematics.ik_palm(targets, np.linspace(-2.8, 2.8, 57))
    chosen, found = kinematics.choose_solution(q, valid, reference=qs[0])
    assert found.all()
    assert np.abs(chosen[0] - qs[0]).max() < 0.06  # within one J3 step of the original
    assert fk_error(arm, chosen, targets) < 1e-6
    centred, _ = kinematics.choose_solution(q, valid)
    span = params.WAM_UPPER - params.WAM_LOWER

    def worst_margin(x):
        return (np.minimum(x - params.WAM_LOWER, params.WAM_UPPER - x) / span).min(-1)

    for i in range(len(qs)):
        assert worst_margin(centred[i]) >= worst_margin(q[i][valid[i]]).max() - 1e-12
    # A target with no solution gives NaN and found False.
    q[1], valid[1] = 0.0, False
    chosen, found = kinematics.choose_solution(q, valid)
    assert not found[1] and np.isnan(chosen[1]).all() and found[[0, 2, 3, 4]].all()


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError):
        kinematics.ik_palm(np.zeros((3, 3, 3)))
    with pytest.raises(ValueError):
        kinematics.ik_palm(np.zeros((1, 4, 4)))  # not a rotation
    with pytest.raises(ValueError):
        kinematics.ik_palm(np.eye(4)[None], np.array([np.nan]))
    with pytest.raises(ValueError):
        kinematics.choose_solution(np.zeros((2, 3, 6)), np.zeros((2, 3), bool))


def test_palm_offset_comes_from_the_model() -> None:
    expected = np.eye(4)
    expected[2, 3] = params.FLANGE_TO_PALM
    np.testing.assert_allclose(kinematics.palm_in_flange(), expected, atol=1e-12)
