"""Candidate generation: table plane, cloud grasp points, palm poses, pruning, IK, finger choice."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import cKDTree
from synthetic_clouds import BOX_CENTRE, BOX_HALF, TABLE_Z, box, box_on_table, table

from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import candidates
from stair_grasp.grasp_planner.hand_model import HandCollisionChecker
from stair_grasp.grasp_planner.settings import FingerParams, IKParams, PointParams

PLANE = np.array([0.0, 0.0, 1.0, -TABLE_Z])
DOWN = np.diag([1.0, -1.0, -1.0])  # palm +z along -z of base
SCENE = box_on_table()


def pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def test_table_plane_found_and_refused() -> None:
    rng = np.random.default_rng(0)
    plane = candidates.estimate_table_plane(SCENE, rng)
    assert plane is not None and np.allclose(plane, PLANE, atol=2e-3)
    blob = rng.normal(size=(2000, 3)) * 0.05 + [0.6, 0.0, 0.0]
    assert candidates.estimate_table_plane(blob, rng) is None
    wall = np.c_[np.full(2000, 0.6), rng.uniform(-0.2, 0.2, (2000, 2))]
    assert candidates.estimate_table_plane(wall, rng) is None  # not level


def test_cloud_points_skip_table_and_unreachable() -> None:
    far = box(np.array([1.5, 0.0, TABLE_Z + 0.05]), BOX_HALF)
    cloud = np.r_[SCENE, far]
    rng = np.random.default_rng(0)
    pts = candidates.cloud_points(cloud, PLANE, PointParams(count=40), rng)
    assert len(pts) == 40
    assert np.all(pts[:, 2] > TABLE_Z + 0.01)
    assert np.all(np.linalg.norm(pts, axis=1) <= 1.1)
    assert np.all(np.abs(pts - BOX_CENTRE) <= BOX_HALF + 1e-9)
    # one per voxel: no two points share a 1 cm voxel
    assert len(np.unique(np.floor(pts / 0.01), axis=0)) == 40
    assert len(candidates.cloud_points(table(), PLANE, PointParams(), rng)) == 0


def test_palm_poses_put_the_point_in_front_of_the_palm() -> None:
    rng = np.random.default_rng(0)
    pts = np.array([[0.6, 0.0, 0.0], [0.5, 0.1, 0.0]])
    R = np.broadcast_to(DOWN, (2, 3, 3, 3)).copy()
    T, index = candidates.palm_poses(pts, R, (0.01, 0.05), rng)
    assert T.shape == (6, 4, 4) and list(index) == [0, 0, 0, 1, 1, 1]
    local = np.einsum("mji,mj->mi", T[:, :3, :3], pts[index] - T[:, :3, 3])
    assert np.allclose(local[:, :2], 0.0) and np.all((local[:, 2] >= 0.01) & (local[:, 2] <= 0.05))


def test_palm_sweep_pruning_is_sound() -> None:
    rng = np.random.default_rng(3)
    from scipy.spatial.transform import Rotation

    n = 300
    R = Rotation.random(n, random_state=rng).as_matrix()
    p = BOX_CENTRE + rng.uniform(-0.08, 0.08, (n, 3))
    poses = np.array([pose(r, x) for r, x in zip(R, p, strict=True)])
    blocked = candidates.palm_sweep_blocked(poses, cKDTree(SCENE), PLANE, 0.004)
    assert 0 < blocked.sum() < n
    checker = HandCollisionChecker(SCENE, np.array([[0, 0, 1.0, TABLE_Z]]))
    for i in np.flatnonzero(blocked):
        for preshape in (0.0, 0.7, 1.4):
            assert checker.collides(poses[i], 0.0, preshape) or not checker.approach_clear(
                poses[i], 0.0, preshape
            )
    above = pose(DOWN, BOX_CENTRE + np.array([0, 0, BOX_HALF[2] + 0.03]))
    inside = pose(DOWN, BOX_CENTRE)
    below_table = pose(np.eye(3), [0.5, 0.3, TABLE_Z - 0.02])
    got = candidates.palm_sweep_blocked(
        np.array([above, inside, below_table]), cKDTree(SCENE), PLANE, 0.004
    )
    assert list(got) == [False, True, True]


def test_ik_solutions_reach_the_pose() -> None:
    targets = np.array([pose(DOWN, [0.55, 0.1, 0.05]), pose(DOWN, [2.5, 0.0, 0.0])])
    q, found = candidates.solve_ik(targets, IKParams())
    assert list(found) == [True, False] and np.isnan(q[1]).all()
    palm = model.fk_palm(model.arm_model(), q[0])
    assert np.allclose(palm.homogeneous, targets[0], atol=1e-6)


def arm_joints_for(T: np.ndarray) -> np.ndarray:
    q, found = candidates.solve_ik(T[None], IKParams())
    assert found[0]
    return q[0]


def test_finger_selection_picks_a_free_preshape_and_rejects_collisions() -> None:
    fingers = FingerParams(spreads=(0.0,), preshapes=(0.7, 1.1))
    selector = candidates.FingerSelector(SCENE, PLANE, fingers, with_arm=True)
    above = pose(DOWN, BOX_CENTRE + np.array([0, 0, BOX_HALF[2] + 0.01]))
    inside = pose(DOWN, BOX_CENTRE + np.array([0, 0, 0.02]))
    poses = np.array([above, inside])
    q = np.array([arm_joints_for(above), arm_joints_for(inside)])
    choice = selector.choose(poses, np.zeros(2), np.full(2, 0.7), q)
    assert list(choice.ok) == [True, False]
    assert choice.preshape[0] in fingers.preshapes and np.isnan(choice.preshape[1])
    assert choice.rejected["hand_collision"] == 1
    checker = HandCollisionChecker(SCENE, np.array([[0, 0, 1.0, TABLE_Z]]))
    assert not checker.collides(above, 0.0, choice.preshape[0])
    assert checker.approach_clear(above, 0.0, choice.preshape[0])


def test_arm_collision_rejects_a_free_hand_whose_forearm_hits_the_cloud() -> None:
    above = pose(DOWN, BOX_CENTRE + np.array([0, 0, BOX_HALF[2] + 0.01]))
    q = arm_joints_for(above)
    arm = model.arm_model()
    data = arm.createData()
    pin.forwardKinematics(arm, data, q)
    elbow = data.oMi[4].translation  # the J4 origin, far from the hand
    g = np.linspace(-0.04, 0.04, 9)
    blob = elbow + np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
    fingers = FingerParams(spreads=(0.0,), preshapes=(0.7,))
    with_blob = candidates.FingerSelector(np.r_[SCENE, blob], PLANE, fingers, with_arm=True)
    choice = with_blob.choose(above[None], np.zeros(1), np.full(1, 0.7), q[None])
    assert not choice.ok[0] and choice.rejected["arm_collision"] == 1
    hand_only = candidates.FingerSelector(np.r_[SCENE, blob], PLANE, fingers, with_arm=False)
    assert hand_only.choose(above[None], np.zeros(1), np.full(1, 0.7), None).ok[0]
    # a selector of the scene without the blob, lent the arm checkers of the one with it
    lent = candidates.FingerSelector(SCENE, PLANE, fingers, with_arm=True, arm_of=with_blob)
    assert not lent.choose(above[None], np.zeros(1), np.full(1, 0.7), q[None]).ok[0]
    own = candidates.FingerSelector(SCENE, PLANE, fingers, with_arm=True)
    assert own.choose(above[None], np.zeros(1), np.full(1, 0.7), q[None]).ok[0]


@pytest.mark.parametrize("bad", [{"spreads": (4.0,)}, {"preshapes": ()}, {"preshapes": (3.0,)}])
def test_finger_params_are_checked(bad: dict) -> None:
    from stair_grasp.grasp_planner.errors import SettingsError

    with pytest.raises(SettingsError):
        FingerParams(**bad)


def test_tolerance_is_the_conventions() -> None:
    assert FingerParams().tolerance == params.COLLISION_TOLERANCE


def test_finger_selection_is_the_first_option_passing_every_check_in_turn() -> None:
    """Each candidate's own preshape first, then the configured ones in order."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    n = 60
    tilt = Rotation.from_rotvec(rng.normal(0.0, 0.5, (n, 3)))
    R = (Rotation.from_matrix(DOWN) * tilt).as_matrix()
    p = BOX_CENTRE + rng.uniform([-0.08, -0.08, 0.0], [0.08, 0.08, 0.12], (n, 3))
    poses = np.array([pose(r, x) for r, x in zip(R, p, strict=True)])
    q, found = candidates.solve_ik(poses, IKParams())
    poses, q = poses[found], q[found]
    spreads = rng.choice([0.0, np.pi / 3], len(poses))
    fingers = FingerParams(preshapes=(0.7, 1.1, 0.35))
    selector = candidates.FingerSelector(SCENE, PLANE, fingers, with_arm=True)
    own = rng.choice([1.1, 1.4], len(poses))  # 1.4: sampled outside the configured options
    choice = selector.choose(poses, spreads, own, q)
    hand, rejected = selector.hand, dict.fromkeys(choice.rejected, 0)
    for i in range(len(poses)):  # one candidate and one check at a time, in order
        why, chosen = "hand_collision", np.nan
        options = [own[i], *(p for p in fingers.preshapes if p != own[i])]
        for preshape in options:
            if hand.collides(poses[i], spreads[i], preshape):
                continue
            if not hand.approach_clear(poses[i], spreads[i], preshape):
                why = "approach_blocked"
            elif not selector._arm_checker(spreads[i], preshape).is_valid(q[i]):
                why = "arm_collision"
            else:
                chosen = preshape
                break
        np.testing.assert_equal(choice.preshape[i], chosen)
        rejected[why] += int(np.isnan(chosen))
    assert choice.rejected == rejected
    assert 0 < choice.ok.sum() < len(poses) and rejected["hand_collision"] > 0


def test_clear_of_table_backs_a_low_hand_off_until_its_closing_fingers_skim_the_table() -> None:
    from stair_grasp.grasp_planner.hand_model import closing_corners, fingertip_reach

    target = np.array([0.6, 0.0, TABLE_Z + 0.02])  # the top of a 2 cm object
    up = np.array([0.0, 0.0, 1.0])
    c, s = np.cos(0.1), np.sin(0.1)
    tilted = DOWN @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    side = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # approach along +x: level
    poses = np.array(
        [
            pose(DOWN, target + 0.02 * up),  # fingertips ~6 cm into the table: backed off
            pose(tilted, target + 0.02 * up),  # the same, tilted
            pose(DOWN, target + 0.2 * up),  # already clear: unchanged
            pose(side, [0.5, 0.0, TABLE_Z + 0.01]),  # level approach: backing off cannot lift
        ]
    )
    spreads, preshapes, targets = np.zeros(4), np.full(4, 0.7), np.tile(target, (4, 1))
    moved, keep = candidates.clear_of_table(poses, spreads, preshapes, targets, PLANE)
    assert list(keep) == [True, True, True, False]
    for T, R in zip(moved[:2], (DOWN, tilted), strict=True):
        corners = closing_corners(0.0, 0.7) @ T[:3, :3].T + T[:3, 3]
        assert corners[:, 2].min() == pytest.approx(TABLE_Z, abs=1e-9)  # skims the table
        assert np.allclose(T[:3, :3], R)
    assert np.allclose(moved[2], poses[2]) and np.allclose(moved[3], poses[3])
    assert np.allclose(moved[0, :2, 3], poses[0, :2, 3])  # straight back along the approach
    # refused when backing off would leave the grasp point beyond the fingertips' reach
    deep = target - (fingertip_reach(0.7) - 0.03) * up  # already near the limit before
    _, keep = candidates.clear_of_table(poses[:1], spreads[:1], preshapes[:1], deep[None], PLANE)
    assert not keep[0]
    # no plane: nothing moves
    same, keep = candidates.clear_of_table(poses, spreads, preshapes, targets, None)
    assert np.array_equal(same, poses) and keep.all()


def test_object_centres_keep_to_one_object() -> None:
    left = box(np.array([0.6, -0.05, TABLE_Z + 0.05]), BOX_HALF)
    right = box(np.array([0.6, 0.05, TABLE_Z + 0.05]), BOX_HALF)  # 4 cm apart: another object
    objects = cKDTree(np.r_[left, right])
    labels = candidates.object_labels(objects, 0.015)
    assert len(set(labels[: len(left)])) == 1 and len(set(labels[len(left) :])) == 1
    assert labels[0] != labels[-1]
    grasp_points = np.array([[0.6, -0.03, TABLE_Z + 0.1], [0.6, 0.08, TABLE_Z + 0.1], [2.0, 0, 0]])
    centres = candidates.object_centres(grasp_points, objects, labels, 0.2)
    assert np.allclose(centres[0, :2], [0.6, -0.05], atol=2e-3)  # its own box, not the pair's
    assert np.allclose(centres[1, :2], [0.6, 0.05], atol=2e-3)
    assert np.isnan(centres[2]).all()  # nothing near


def test_centre_on_objects_slides_in_the_palm_plane_only() -> None:
    tilted = DOWN @ np.array(
        [[np.cos(0.4), 0, np.sin(0.4)], [0, 1, 0], [-np.sin(0.4), 0, np.cos(0.4)]]
    )
    poses = np.array(
        [pose(DOWN, [0.58, 0.02, 0.1]), pose(tilted, [0.6, 0.0, 0.1]), pose(DOWN, [0.5, 0, 0])]
    )
    centres = np.array([[0.6, 0.0, -0.05], [0.62, 0.01, -0.05], [np.nan] * 3])
    moved = candidates.centre_on_objects(poses, centres)
    for T, c in zip(moved[:2], centres[:2], strict=True):
        local = T[:3, :3].T @ (c - T[:3, 3])
        assert np.allclose(local[:2], 0.0, atol=1e-12)  # the approach axis runs through it
    assert np.allclose(moved[:, :3, :3], poses[:, :3, :3])
    depth = [T[:3, 2] @ (c - T[:3, 3]) for T, c in zip(poses[:2], centres[:2], strict=True)]
    assert np.allclose(
        depth, [T[:3, 2] @ (c - T[:3, 3]) for T, c in zip(moved[:2], centres[:2], strict=True)]
    )
    assert np.array_equal(moved[2], poses[2])
