"""Depth views rendered from a cloud, and the viewpoint of a cloud that gives none."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_clouds import BOX_CENTRE, BOX_HALF, TABLE_Z, box, box_on_table, table

from stair_grasp.common.imaging import project
from stair_grasp.grasp_planner import cloud_views, occlusion

#: A viewpoint straight above the synthetic box.
ABOVE = np.array([[0.6, 0.0, 1.0]])
#: Where three synthetic boxes stand on the table (x, y).
THREE_BOXES = ((0.5, -0.15), (0.65, 0.1), (0.8, -0.05))


def test_a_view_rendered_from_above_sees_over_the_box_and_not_into_it() -> None:
    (view,) = cloud_views.rendered_views(box_on_table(), ABOVE)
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
    (view,) = cloud_views.rendered_views(box_on_table(), np.array([[0.0, 0.0, 0.0]]))
    z = TABLE_Z + 0.03
    near, far = BOX_CENTRE[0] - BOX_HALF[0] - 0.02, BOX_CENTRE[0] + BOX_HALF[0] + 0.02
    points = np.array([[near, 0.0, z], [far, 0.0, z]])
    assert occlusion.seen_empty(points, [view]).tolist() == [True, False]


def test_a_cloud_of_one_point_renders_no_view() -> None:
    assert cloud_views.rendered_views(np.zeros((1, 3)), np.zeros((0, 3))) == []


def test_rendered_views_have_no_holes_on_the_cloud_s_surfaces() -> None:
    """A pixel is about as wide as the points' spacing, and one no point fell on takes its
    neighbour's depth: the table seen from above has a depth under every point."""
    cloud = box_on_table()
    (view,) = cloud_views.rendered_views(cloud, ABOVE)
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
    (view,) = cloud_views.rendered_views(full, np.array([camera]))
    u, v, z, inside = project(full, view.K, view.T_cam_base, view.depth.shape)
    seen = full[inside & (z < view.depth[v, u] + 0.002)]
    assert 0.5 * len(full) < len(seen) < 0.8 * len(full)
    centre = np.median(seen, axis=0)
    towards = cloud_views.estimated_viewpoint(seen) - centre
    expected = np.array(camera) - centre
    cos = towards @ expected / np.linalg.norm(towards) / np.linalg.norm(expected)
    assert np.degrees(np.arccos(cos)) < 20.0
