"""hand_hidden: the share of the open hand in space no camera saw empty, on views of known depth."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.grasp_planner import features, hand_model, occlusion
from stair_grasp.grasp_planner.occlusion import DepthView
from stair_grasp.schemas import CameraView

#: A 200 x 200 camera 1 m above the origin looking straight down (its z is -z of `base`).
K = np.array([[200.0, 0.0, 100.0], [0.0, 200.0, 100.0], [0.0, 0.0, 1.0]])
T_BASE_CAM = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 0.0, 1.0]]
)
#: A palm 30 cm above the table, facing down onto it.
DOWN = np.diag([1.0, -1.0, -1.0, 1.0])
DOWN[2, 3] = 0.30


def floor_view(depth: float = 1.0, hole: bool = False) -> DepthView:
    """The camera seeing a floor at z = 1 - depth; with `hole`, no return in the left half."""
    image = np.full((200, 200), depth, dtype=np.float32)
    if hole:
        image[:, :100] = 0.0
    view = DepthView.of(CameraView(name="top", K=K, T_base_cam=T_BASE_CAM, depth=image))
    assert view is not None
    return view


def test_points_in_front_of_the_surface_are_seen_empty_and_the_rest_hidden() -> None:
    view = floor_view()
    points = np.array(
        [
            [0.0, 0.0, 0.5],  # between the camera and the floor
            [0.1, -0.1, 0.02],  # 2 cm above the floor: past the margin
            [0.0, 0.0, 0.005],  # on the floor, within the margin
            [0.0, 0.0, -0.1],  # under the floor
            [3.0, 0.0, 0.5],  # outside the image
            [0.0, 0.0, 1.5],  # behind the camera
        ]
    )
    seen = occlusion.seen_empty(points, [view])
    assert seen.tolist() == [True, True, False, False, False, False]


def test_a_pixel_without_a_return_sees_nothing_and_a_second_view_can() -> None:
    points = np.array([[-0.2, 0.0, 0.5], [0.2, 0.0, 0.5]])  # left and right of the centre
    assert occlusion.seen_empty(points, [floor_view(hole=True)]).tolist() == [False, True]
    both = [floor_view(hole=True), floor_view()]
    assert occlusion.seen_empty(points, both).tolist() == [True, True]


def test_a_hand_above_the_seen_floor_is_visible_and_one_under_it_hidden() -> None:
    views = [floor_view()]
    below = DOWN.copy()
    below[2, 3] = -0.30
    poses = np.stack([DOWN, below])
    hidden = occlusion.hand_hidden(poses, np.array([0.0, 0.0]), np.array([0.7, 0.7]), views)
    assert hidden.tolist() == [0.0, 1.0]


def test_a_hand_half_behind_a_step_is_half_hidden() -> None:
    """The floor seen 20 cm higher in the image's left half (x < 0): the part of the hand on that
    side and not above the step by more than the margin lies behind it."""
    image = np.full((200, 200), 1.0, dtype=np.float32)
    image[:, :100] = 0.8
    view = DepthView.of(CameraView(name="top", K=K, T_base_cam=T_BASE_CAM, depth=image))
    assert view is not None
    pose = DOWN.copy()
    pose[2, 3] = 0.25
    hidden = occlusion.hand_hidden(pose[None], np.zeros(1), np.full(1, 0.7), [view])[0]
    corners = hand_model.hand_corners(0.0, 0.7) @ pose[:3, :3].T + pose[:3, 3]
    expected = np.mean((corners[:, 0] < 0.0) & (corners[:, 2] <= 0.2 + occlusion.SEEN_MARGIN))
    assert 0.0 < hidden < 1.0
    assert hidden == pytest.approx(expected)


def test_without_depth_views_nothing_is_hidden() -> None:
    no_depth = CameraView(
        name="stereo", K=K, T_base_cam=T_BASE_CAM, image=np.zeros((200, 200), np.uint8)
    )
    assert occlusion.depth_views([no_depth]) == []
    out = occlusion.hand_hidden(DOWN[None], np.zeros(1), np.full(1, 0.7), [])
    assert out.tolist() == [0.0]


def test_the_last_hand_feature_is_hand_hidden() -> None:
    assert features.HAND_FEATURE_NAMES[-1] == "hand_hidden"
    at = len(features.HAND_FEATURE_NAMES) - 1
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-0.05, 0.05, (300, 2)), rng.uniform(0.0, 0.06, 300)])
    row = features.compute_features(cloud, DOWN[None], [0.0], [0.7], None, [floor_view()])[0]
    assert row[at] == 0.0
    below = DOWN.copy()
    below[2, 3] = -0.30
    row = features.compute_features(cloud, below[None], [0.0], [0.7], None, [floor_view()])[0]
    assert row[at] == 1.0


def test_a_known_hand_hidden_is_taken_as_given_and_checked_for_shape() -> None:
    """The planner computes hand_hidden first (to drop hidden hands before the rest); given, the
    features carry it and match those computed from the views."""
    at = len(features.HAND_FEATURE_NAMES) - 1
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-0.05, 0.05, (300, 2)), rng.uniform(0.0, 0.06, 300)])
    below = DOWN.copy()
    below[2, 3] = -0.30
    poses, spreads, preshapes = np.stack([DOWN, below]), np.zeros(2), np.full(2, 0.7)
    views = [floor_view()]
    hidden = occlusion.hand_hidden(poses, spreads, preshapes, views)
    given = features.compute_features(cloud, poses, spreads, preshapes, None, views, hidden)
    np.testing.assert_array_equal(
        given, features.compute_features(cloud, poses, spreads, preshapes, None, views)
    )
    assert given[:, at].tolist() == [0.0, 1.0]
    with pytest.raises(ValueError, match="hidden"):
        features.compute_features(cloud, poses, spreads, preshapes, None, views, hidden[:1])
