"""The hand's collision boxes, its collision and approach checks, and its grasp geometry."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stair_grasp.common.robot import params
from stair_grasp.grasp_planner import hand_model

DOWN = np.diag([1.0, -1.0, -1.0])  # palm facing the table (+z of the palm along -z of base)


def palm_down_at(height: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = DOWN
    T[2, 3] = height
    return T


def grid(x: tuple[float, float], y: tuple[float, float], z: float, step=0.003) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(*x, step), np.arange(*y, step))
    return np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]


TABLE = grid((-0.25, 0.25), (-0.25, 0.25), 0.0)


def test_boxes_are_the_conventions() -> None:
    boxes = hand_model.hand_boxes(0.0, 0.0)
    assert len(boxes) == 7
    sizes = [tuple(np.round(2 * b.halfSide, 6)) for b, _ in boxes]
    assert sizes[0] == (0.09, 0.124, 0.084)
    assert sorted(sizes[1:]) == [(0.05, 0.022, 0.016)] * 3 + [(0.07, 0.025, 0.018)] * 3
    np.testing.assert_allclose(boxes[0][1][:3, 3], [0, 0, params.PALM_Z_MIN / 2])


@pytest.mark.parametrize("spread", [0.0, 1.0, np.pi])
def test_flat_and_upright_proximal_bars(spread: float) -> None:
    half = hand_model.box_half_extents()
    prox = [k for k in range(1, 7) if np.isclose(2 * half[k, 0], params.PROXIMAL_LENGTH)]
    knuckles = params.knuckle_positions(spread)
    directions = params.finger_directions(spread)
    flat = hand_model.box_poses(spread, 0.0)
    upright = hand_model.box_poses(spread, np.pi / 2)
    for i, k in enumerate(prox):
        expected = knuckles[i] + directions[i] * params.PROXIMAL_LENGTH / 2
        np.testing.assert_allclose(flat[k][:3, 3], expected, atol=1e-12)
        expected = knuckles[i] + [0, 0, params.PROXIMAL_LENGTH / 2]
        np.testing.assert_allclose(upright[k][:3, 3], expected, atol=1e-12)


def test_fingertip_reach() -> None:
    # Flat fingers: the distal bar rises at the fixed 42 deg bend from the proximal tip.
    bend = params.DISTAL_BEND
    flat = (
        params.KNUCKLE_HEIGHT
        + params.DISTAL_LENGTH * np.sin(bend)
        + params.DISTAL_THICKNESS / 2 * np.cos(bend)
    )
    assert hand_model.fingertip_reach(0.0) == pytest.approx(flat, abs=1e-9)
    upright = hand_model.fingertip_reach(np.pi / 2)
    assert params.KNUCKLE_HEIGHT + params.PROXIMAL_LENGTH < upright < 0.13
    assert hand_model.fingertip_reach(2.4) < upright


def test_table_cloud_collision_threshold() -> None:
    checker = hand_model.HandCollisionChecker(TABLE)
    reach = hand_model.fingertip_reach(0.5)
    tol = params.COLLISION_TOLERANCE
    voxel = hand_model.OCTREE_RESOLUTION
    assert not checker.collides(palm_down_at(reach + voxel + 0.002), 0.0, 0.5)
    assert checker.collides(palm_down_at(reach - tol - 0.002), 0.0, 0.5)
    assert checker.collides(palm_down_at(0.02), 0.0, 0.5)
    # The palm itself pressed into the table.
    assert checker.collides(palm_down_at(-0.02), 0.0, 2.4)


def deepest_reach(preshape: float, shrink: float) -> float:
    """How far along +z the finger boxes, each shrunk by `shrink` on every side, reach."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    half = hand_model.box_half_extents()[1:] - shrink
    poses = hand_model.box_poses(0.0, preshape)[1:]
    corners = np.einsum("kij,ckj->kci", poses[:, :3, :3], signs[:, None, :] * half[None])
    return float((corners[..., 2] + poses[:, None, 2, 3]).max())


def test_table_halfspace_is_exact() -> None:
    checker = hand_model.HandCollisionChecker(None, halfspaces=np.array([[0.0, 0.0, 2.0, 0.0]]))
    # Collision means some of the table lies more than the tolerance inside a box.
    limit = deepest_reach(0.5, params.COLLISION_TOLERANCE)
    assert limit < hand_model.fingertip_reach(0.5) - params.COLLISION_TOLERANCE
    assert not checker.collides(palm_down_at(limit + 0.0002), 0.0, 0.5)
    assert checker.collides(palm_down_at(limit - 0.0002), 0.0, 0.5)
    # A palm facing up, under the table top.
    assert checker.collides(np.eye(4), 0.0, 0.5)


def test_approach_line() -> None:
    # An object between the open fingers, and a bar crossing 10 cm behind the palm surface.
    block = np.array(
        [[x, y, z] for x in (-0.02, 0, 0.02) for y in (-0.02, 0, 0.02) for z in (0.03, 0.07)]
    )
    bar = grid((-0.1, 0.1), (-0.01, 0.01), -0.10)
    checker = hand_model.HandCollisionChecker(block)
    assert not checker.collides(np.eye(4), 0.0, 0.5)
    assert checker.approach_clear(np.eye(4), 0.0, 0.5)
    blocked = hand_model.HandCollisionChecker(np.vstack([block, bar]))
    assert not blocked.collides(np.eye(4), 0.0, 0.5)
    assert not blocked.approach_clear(np.eye(4), 0.0, 0.5)
    # A bar beyond the 5 cm approach does not block it.
    far_bar = grid((-0.1, 0.1), (-0.01, 0.01), -0.16)
    assert hand_model.approach_clear(np.vstack([block, far_bar]), np.eye(4), 0.0, 0.5)
    # Fingers swept through a thin sheet on the way in are caught.
    sheet = grid((-0.2, 0.2), (-0.2, 0.2), 0.0)
    assert not hand_model.approach_clear(sheet, palm_down_at(0.05), 0.0, 0.5)


def test_one_shot_forms_and_empty_scene() -> None:
    T = palm_down_at(0.03)
    assert hand_model.hand_collides(TABLE, T, 0.0, 0.5)
    assert hand_model.hand_collides(hand_model.make_octree(TABLE), T, 0.0, 0.5)
    empty = hand_model.HandCollisionChecker(np.zeros((0, 3)))
    assert not empty.collides(T, 0.0, 0.5) and empty.approach_clear(T, 0.0, 0.5)


def test_grasp_region() -> None:
    pts = np.array(
        [
            [0.0, 0.0, 0.05],  # between the fingers
            [0.0, 0.0, -0.01],  # behind the palm surface
            [0.0, 0.0, 0.2],  # beyond the fingertips
            [0.07, 0.0, 0.05],  # beside the hand at spread 0; between F1 and F2 at pi/2
            [0.0, 0.3, 0.05],  # far away
        ]
    )
    np.testing.assert_array_equal(
        hand_model.points_in_grasp_region(pts, 0.0), [True, False, False, False, False]
    )
    np.testing.assert_array_equal(
        hand_model.points_in_grasp_region(pts, np.pi / 2), [True, False, False, True, False]
    )
    # More open fingers sweep a larger volume.
    cloud = np.random.default_rng(5).uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.15], (5000, 3))
    wide = hand_model.points_in_grasp_region(cloud, 0.0, 0.3)
    narrow = hand_model.points_in_grasp_region(cloud, 0.0)
    assert narrow.sum() < wide.sum() and not np.any(narrow & ~wide)


def test_points_in_palm_frame() -> None:
    T = palm_down_at(0.3)
    T[:3, 3] += [0.5, -0.1, 0.0]
    pts = np.array([[0.5, -0.1, 0.25], [0.6, -0.1, 0.3]])
    np.testing.assert_allclose(
        hand_model.points_in_palm_frame(pts, T), [[0, 0, 0.05], [0.1, 0, 0]], atol=1e-12
    )


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError):
        hand_model.box_poses(-0.5, 0.0)
    with pytest.raises(ValueError):
        hand_model.box_poses(0.0, 3.0)
    with pytest.raises(ValueError):
        hand_model.points_in_grasp_region(np.zeros((4, 2)), 0.0)
    with pytest.raises(ValueError):
        hand_model.HandCollisionChecker(TABLE).collides(np.zeros((4, 4)), 0.0, 0.0)
    with pytest.raises(ValueError):
        hand_model.HandCollisionChecker(None, halfspaces=np.zeros((1, 4)))
    with pytest.raises(ValueError):
        hand_model.make_octree(np.zeros((0, 3)))
    checker, poses = hand_model.HandCollisionChecker(TABLE), np.tile(np.eye(4), (2, 1, 1))
    with pytest.raises(ValueError, match="spreads and preshapes"):
        checker.collides_many(poses, [0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="preshape"):
        checker.approach_clear_many(poses, [0.0, 0.0], [0.0, np.nan])
    with pytest.raises(ValueError, match="orthonormal"):
        checker.collides_many(np.zeros((2, 4, 4)), [0.0, 0.0], [0.0, 0.0])
    assert checker.collides_many(np.zeros((0, 4, 4)), [], []).shape == (0,)


def scene_cloud(rng: np.random.Generator) -> np.ndarray:
    """Noisy surfaces as a depth camera sees them (a box, a ball, a bar) and a solid block."""
    half = np.array([0.03, 0.05, 0.04])
    box = rng.uniform(-1, 1, (3000, 3)) * half
    face, rows = rng.integers(3, size=len(box)), np.arange(len(box))
    box[rows, face] = np.sign(box[rows, face]) * half[face]
    v = rng.normal(size=(1500, 3))
    ball = [0.12, 0.0, 0.04] + 0.04 * v / np.linalg.norm(v, axis=1, keepdims=True)
    bar = np.c_[rng.uniform(-0.15, 0.15, 800), np.full(800, 0.1), rng.uniform(0.1, 0.11, 800)]
    g = np.arange(0.0, 0.04, 0.002)
    block = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3) + np.array([-0.16, -0.1, 0.0])
    cloud = np.concatenate([box + np.array([0.0, 0.0, 0.04]), ball, bar, block])
    return cloud + rng.normal(0.0, 0.001, cloud.shape)


def coal_reference(
    checker: hand_model.HandCollisionChecker, octree, plane, T: np.ndarray, s: float, p: float
) -> tuple[bool, bool]:
    """(collides, approach clear) asked of coal box by box, one pose at a time."""
    import coal

    tol = params.COLLISION_TOLERANCE
    scene = [
        (octree, coal.Transform3s()),
        (coal.Halfspace(plane[:3], plane[3]), coal.Transform3s()),
    ]

    def hits(half: np.ndarray, pose: np.ndarray) -> bool:
        box = coal.Box(*np.maximum(2 * (half - tol), 1e-6))
        tf = coal.Transform3s(pose[:3, :3].copy(), pose[:3, 3].copy())
        return any(
            coal.collide(box, tf, obstacle, at, coal.CollisionRequest(), coal.CollisionResult())
            for obstacle, at in scene
        )

    half = hand_model.box_half_extents()
    boxes = hand_model.box_poses(s, p)
    collides = any(hits(h, T @ b) for h, b in zip(half, boxes, strict=True))
    back = np.eye(4)
    back[2, 3] = -params.APPROACH_DISTANCE / 2
    swept = half[0] + [0.0, 0.0, params.APPROACH_DISTANCE / 2]
    clear = not hits(swept, T @ back @ boxes[0]) and not any(
        hits(h, T @ step @ b)
        for step in checker._backs
        for h, b in zip(half[1:], boxes[1:], strict=True)
    )
    return collides, clear


@pytest.mark.parametrize("max_cells", [hand_model._MAX_CELLS, 500])  # 500: a coarsened grid
def test_batched_checks_are_coals_answers_box_by_box(
    max_cells: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    from scipy.spatial.transform import Rotation

    monkeypatch.setattr(hand_model, "_MAX_CELLS", max_cells)

    rng = np.random.default_rng(11)
    cloud = scene_cloud(rng)
    octree = hand_model.make_octree(cloud)
    plane = np.array([0.0, 0.0, 1.0, -0.002])  # the table, just below the objects
    checker = hand_model.HandCollisionChecker(octree, plane[None])
    M = 160
    tilt = Rotation.from_rotvec(rng.normal(0.0, 0.4, (M // 2, 3)))
    from_above = (Rotation.from_matrix(DOWN) * tilt).as_matrix()  # half of them from above
    R = np.concatenate([from_above, Rotation.random(M - M // 2, random_state=rng).as_matrix()])
    T = np.tile(np.eye(4), (M, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = cloud[rng.integers(len(cloud), size=M)] - R[:, :, 2] * rng.uniform(
        0.0, 0.12, (M, 1)
    )
    spread = rng.choice([0.0, np.pi / 3, 2.0], M)
    preshape = rng.choice([0.0, 0.35, 0.7, 1.1, 2.0], M)
    calls = []
    coal_hits = checker._hits
    checker._hits = lambda *a: calls.append(1) or coal_hits(*a)  # type: ignore[method-assign]
    collides = checker.collides_many(T, spread, preshape)
    clear = checker.approach_clear_many(T, spread, preshape)
    expected = np.array(
        [coal_reference(checker, octree, plane, T[i], spread[i], preshape[i]) for i in range(M)]
    )
    np.testing.assert_array_equal(collides, expected[:, 0])
    np.testing.assert_array_equal(clear, expected[:, 1])
    assert 0 < collides.sum() < M and 0 < clear.sum() < M
    assert 0 < len(calls) < 2 * M  # coal settled the unclear boxes, numpy the rest
    for i in range(0, M, 7):  # the one-pose forms are the batch's
        assert checker.collides(T[i], spread[i], preshape[i]) == collides[i]
        assert checker.approach_clear(T[i], spread[i], preshape[i]) == clear[i]


def test_an_octree_with_pruned_nodes_leaves_every_box_to_coal() -> None:
    class PrunedOctree:  # one occupied node twice the voxel size
        def getResolution(self) -> float:  # noqa: N802 (coal's names)
            return 0.005

        def getOccupancyThres(self) -> float:  # noqa: N802
            return 0.5

        def toBoxes(self) -> list:  # noqa: N802
            return [np.array([0.0, 0.0, 0.0, 0.01, 1.0, 0.5])]

    voxels = hand_model._Voxels.of_octree(PrunedOctree(), np.full((1, 3), 0.01))  # type: ignore[arg-type]
    hit, unsure = voxels.classify(np.eye(4)[None], np.zeros(1, int))
    assert not hit[0] and unsure[0]


def test_the_cells_of_points_are_the_occupied_voxels_of_their_octree() -> None:
    rng = np.random.default_rng(11)
    res = hand_model.OCTREE_RESOLUTION
    # points on cell boundaries (in float32) and in general position, both sides of zero
    edges = np.round(rng.uniform(-60, 60, (2000, 3))) * res
    pts = np.r_[edges, rng.uniform(-0.3, 0.3, (5000, 3)), rng.normal(0.0, 1e-4, (500, 3))]
    halves = np.full((1, 3), 0.01)
    boxes = np.tile(np.eye(4), (3000, 1, 1))
    boxes[:, :3, :3] = Rotation.random(3000, random_state=1).as_matrix()
    boxes[:, :3, 3] = rng.uniform(-0.35, 0.35, (3000, 3))
    for cloud in (pts, pts.astype(np.float32)):
        octree = hand_model.make_octree(cloud, res)
        a = hand_model._Voxels.of_octree(octree, halves)
        b = hand_model._Voxels(hand_model._octree_cells(cloud, res), res, True, halves)
        assert np.array_equal(a._origin, b._origin) and np.array_equal(a._span, b._span)
        assert np.array_equal(a._keys, b._keys) and np.array_equal(a._table, b._table)
        kinds = np.zeros(len(boxes), int)
        assert all(map(np.array_equal, a.classify(boxes, kinds), b.classify(boxes, kinds)))


def test_a_checker_of_points_answers_as_one_of_their_whole_octree() -> None:
    """Given points, the checker keeps one per octree cell (the same cells filled)."""
    rng = np.random.default_rng(12)
    cloud = np.repeat(scene_cloud(rng), 3, axis=0) + rng.normal(0.0, 0.001, (1, 3))
    plane = np.array([[0.0, 0.0, 1.0, -0.002]])
    whole = hand_model.HandCollisionChecker(hand_model.make_octree(cloud), plane)
    thinned = hand_model.HandCollisionChecker(cloud, plane)
    M = 400
    T = np.tile(np.eye(4), (M, 1, 1))
    T[:, :3, :3] = Rotation.random(M, random_state=2).as_matrix()
    T[:, :3, 3] = cloud[rng.integers(len(cloud), size=M)] + rng.normal(0.0, 0.04, (M, 3))
    spread, preshape = rng.choice([0.0, 1.0, 2.0], M), rng.choice([0.35, 0.7, 1.1], M)
    collides = whole.collides_many(T, spread, preshape)
    assert 0 < collides.sum() < M
    np.testing.assert_array_equal(thinned.collides_many(T, spread, preshape), collides)
    np.testing.assert_array_equal(
        thinned.approach_clear_many(T, spread, preshape),
        whole.approach_clear_many(T, spread, preshape),
    )


def test_closing_corners_bound_the_closing_fingers() -> None:
    for preshape in (0.0, 0.35, 0.7, 1.1, 1.6):
        swept = hand_model.closing_corners(0.0, preshape)
        assert swept[:, 2].max() >= hand_model.fingertip_reach(preshape) - 1e-12
        for a in np.linspace(preshape, max(preshape, np.pi / 2), 7):
            assert hand_model.fingertip_reach(float(a)) <= swept[:, 2].max() + 2e-3
    # from a wide preshape the fingertips reach out further on the way to upright
    assert (
        hand_model.closing_corners(0.0, 0.35)[:, 2].max() > hand_model.fingertip_reach(0.35) + 0.02
    )
