"""hand_hidden: the share of the open hand in space no camera saw empty, on views of known depth
and on views rendered from a cloud."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_clouds import BOX_CENTRE, BOX_HALF, TABLE_Z, box, box_on_table, table

from stair_grasp.common.imaging import project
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


def test_the_last_feature_is_hand_hidden() -> None:
    assert features.FEATURE_NAMES[-1] == "hand_hidden"
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-0.05, 0.05, (300, 2)), rng.uniform(0.0, 0.06, 300)])
    row = features.compute_features(cloud, DOWN[None], [0.0], [0.7], None, [floor_view()])[0]
    assert row[-1] == 0.0
    below = DOWN.copy()
    below[2, 3] = -0.30
    row = features.compute_features(cloud, below[None], [0.0], [0.7], None, [floor_view()])[0]
    assert row[-1] == 1.0


#: A viewpoint straight above the synthetic box.
ABOVE = np.array([[0.6, 0.0, 1.0]])
#: Where three synthetic boxes stand on the table (x, y).
THREE_BOXES = ((0.5, -0.15), (0.65, 0.1), (0.8, -0.05))


def test_a_view_rendered_from_above_sees_over_the_box_and_not_into_it() -> None:
    (view,) = occlusion.rendered_views(box_on_table(), ABOVE)
    top = BOX_CENTRE[2] + BOX_HALF[2]
    points = np.array(
        [
            [0.6, 0.0, top + 0.03],  # over the box
            [0.6, 0.0, BOX_CENTRE[2]],  # inside it
            [0.8, 0.2, TABLE_Z + 0.05],  # over the bare table
            [0.8, 0.2, TABLE_Z - 0.05],  # under the table
        ]
    )
    assert occlusion.seen_empty(points, [view]).tolist() == [True, False, True, False]


def test_a_view_rendered_from_a_viewpoint_hides_the_shadow_behind_the_box() -> None:
    """Seen from low on -x, the space just past the box's far face lies in its shadow; the same
    height just before its near face was seen empty."""
    (view,) = occlusion.rendered_views(box_on_table(), np.array([[0.0, 0.0, 0.0]]))
    z = TABLE_Z + 0.03
    near, far = BOX_CENTRE[0] - BOX_HALF[0] - 0.02, BOX_CENTRE[0] + BOX_HALF[0] + 0.02
    points = np.array([[near, 0.0, z], [far, 0.0, z]])
    assert occlusion.seen_empty(points, [view]).tolist() == [True, False]


def test_a_cloud_of_one_point_renders_no_view() -> None:
    assert occlusion.rendered_views(np.zeros((1, 3)), np.zeros((0, 3))) == []


def test_rendered_views_have_no_holes_on_the_cloud_s_surfaces() -> None:
    """A pixel is about as wide as the points' spacing, and one no point fell on takes its
    neighbour's depth: the table seen from above has a depth under every point."""
    cloud = box_on_table()
    (view,) = occlusion.rendered_views(cloud, ABOVE)
    u, v, _, inside = project(cloud, view.K, view.T_cam_base, view.depth.shape)
    assert inside.all()
    assert (view.depth[v, u] > 0).all()


@pytest.mark.parametrize("camera", [(-0.15, 0.0, 0.62), (0.6, -0.8, 0.5), (1.2, 0.3, 0.7)])
def test_a_cloud_without_viewpoints_is_seen_from_where_its_camera_stood(
    camera: tuple[float, float, float],
) -> None:
    """Three boxes on the table as one camera sees them (the points its rendered view holds
    unhidden): the estimated viewpoint lies within 20 degrees of that camera's direction (from
    above, the robot's mast camera is 45 degrees off)."""
    full = np.r_[
        table(),
        *(box(np.array([x, y, BOX_CENTRE[2]]), BOX_HALF) for x, y in THREE_BOXES),
    ]
    (view,) = occlusion.rendered_views(full, np.array([camera]))
    u, v, z, inside = project(full, view.K, view.T_cam_base, view.depth.shape)
    seen = full[inside & (z < view.depth[v, u] + 0.002)]
    assert 0.5 * len(full) < len(seen) < 0.8 * len(full)
    centre = np.median(seen, axis=0)
    towards = occlusion.estimated_viewpoint(seen) - centre
    expected = np.array(camera) - centre
    cos = towards @ expected / np.linalg.norm(towards) / np.linalg.norm(expected)
    assert np.degrees(np.arccos(cos)) < 20.0
