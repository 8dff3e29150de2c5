"""The hand-geometry features (beyond the paper's 19) on synthetic scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stair_grasp.grasp_planner import features as ft
from stair_grasp.grasp_planner import hand_model, occlusion
from stair_grasp.grasp_planner.grasp_geometry import (
    GEOMETRY_FEATURE_NAMES,
    PALM_FRONT_DEPTH,
    table_frame,
)
from stair_grasp.grasp_planner.object_features import OBJECT_FEATURE_NAMES

IDX = {name: k for k, name in enumerate(ft.FEATURE_NAMES)}
#: The table: z = 0 in `base`.
TABLE = (0.0, 0.0, 1.0, 0.0)
#: The palm 15 cm above the table, approaching straight down (palm +z = -z of `base`).
DOWN = np.eye(4)
DOWN[:3, :3] = Rotation.from_euler("x", np.pi).as_matrix()
DOWN[:3, 3] = (0.5, 0.0, 0.15)


def feats(points_palm: np.ndarray, pose: np.ndarray = DOWN, spread=0.0, preshape=0.7) -> dict:
    """The features of one candidate, its cloud given in its palm frame."""
    pts = np.asarray(points_palm, float).reshape(-1, 3) @ pose[:3, :3].T + pose[:3, 3]
    row = ft.compute_features(pts, pose[None], [spread], [preshape], TABLE)[0]
    return dict(zip(ft.FEATURE_NAMES, row, strict=True))


def grid(xs, ys, zs) -> np.ndarray:
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


def test_the_features_are_the_papers_19_then_geometry_occlusion_and_the_object() -> None:
    assert ft.HAND_FEATURE_NAMES == (
        ft.PAPER_FEATURE_NAMES + GEOMETRY_FEATURE_NAMES + occlusion.OCCLUSION_FEATURE_NAMES
    )
    assert ft.FEATURE_NAMES == ft.HAND_FEATURE_NAMES + OBJECT_FEATURE_NAMES
    assert len(ft.PAPER_FEATURE_NAMES) == 19
    assert len(set(ft.FEATURE_NAMES)) == len(ft.FEATURE_NAMES)


def test_a_top_down_hand_knows_its_height_and_its_fingertips_clearance() -> None:
    f = feats(np.zeros((0, 3)), preshape=1.2)
    assert f["spread"] == 0.0 and f["preshape"] == 1.2
    assert f["approach_down"] == pytest.approx(1.0)
    assert f["palm_height"] == pytest.approx(0.15)
    reach = max(hand_model.fingertip_reach(a) for a in np.linspace(1.2, 2.44, 50))
    assert f["tip_clearance"] == pytest.approx(0.15 - reach, abs=2e-3)


def test_a_side_approach_keeps_its_fingertips_at_palm_height() -> None:
    side = np.eye(4)
    side[:3, :3] = Rotation.from_euler("y", np.pi / 2).as_matrix()  # palm +z along +x of base
    side[:3, 3] = (0.4, 0.0, 0.08)
    f = feats(np.zeros((0, 3)), side)
    assert f["approach_down"] == pytest.approx(0.0, abs=1e-12)
    assert f["tip_clearance"] == pytest.approx(f["palm_height"]) == pytest.approx(0.08)


def test_an_off_centre_object_between_the_fingers() -> None:
    # voxel-sized samples, 2 cm apart: each is its own voxel centroid
    inside = grid([-0.01, 0.01], [0.0, 0.02], [0.03, 0.05])
    assert hand_model.points_in_grasp_region(inside, 0.0, 0.7).all()
    f = feats(inside)
    assert f["grasp_offset_h"] == pytest.approx(0.01, abs=1e-9)
    assert f["grasp_offset_v"] == pytest.approx(0.0, abs=1e-9)
    assert f["grasp_width_h"] == pytest.approx(0.01, abs=1e-6)
    assert f["grasp_width_v"] == pytest.approx(0.01, abs=1e-6)
    assert f["grasp_depth"] == pytest.approx(0.04, abs=1e-9)
    assert (f["grasp_near"], f["grasp_far"]) == pytest.approx((0.03, 0.05), abs=1e-9)
    assert f["grasp_balance"] == pytest.approx(0.0)  # half the weight on either side of the axis
    assert f["grasp_top"] == pytest.approx(0.15 - 0.03, abs=1e-9)  # the nearest to the palm


def test_an_object_on_one_side_only_is_unbalanced() -> None:
    one_side = grid([-0.01, 0.01], [0.02], [0.03, 0.05])
    assert feats(one_side)["grasp_balance"] == pytest.approx(0.5)


def test_an_empty_grasp_region_gives_zeros() -> None:
    behind = grid([-0.02, 0.02], [0.0], [-0.04])  # behind the palm
    f = feats(behind)
    grasp = [n for n in GEOMETRY_FEATURE_NAMES if n.startswith("grasp_")]
    assert {n: f[n] for n in grasp} == dict.fromkeys(grasp, 0.0)


def test_palm_front_is_the_surface_just_in_front_of_the_palm() -> None:
    near = grid([-0.02, 0.0, 0.02], [-0.04, -0.02, 0.0, 0.02, 0.04], [PALM_FRONT_DEPTH / 2])
    far = near + np.array([0.0, 0.0, PALM_FRONT_DEPTH])
    assert feats(far)["palm_front"] == 0.0
    both = feats(np.r_[near, far])
    assert both["palm_front"] == pytest.approx(both["contact_local"] / 2)


def test_the_tables_normal_points_up_whichever_way_the_plane_is_written() -> None:
    # -2z + 0.4 = 0: the table at z = 0.2
    n, d = table_frame((0.0, 0.0, -2.0, 0.4), np.zeros((0, 3)))
    assert n == pytest.approx((0.0, 0.0, 1.0)) and d == pytest.approx(-0.2)


@pytest.mark.parametrize("plane", [(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (np.nan, 0, 1, 0)])
def test_a_bad_table_plane_is_refused(plane) -> None:
    with pytest.raises(ValueError, match="table plane"):
        ft.compute_features(np.zeros((3, 3)), DOWN[None], [0.0], [0.7], plane)


def test_without_a_table_the_lowest_point_stands_in() -> None:
    cloud = grid([0.4, 0.5], [0.0, 0.1], [0.02, 0.07])
    n, d = table_frame(None, cloud)
    assert n == pytest.approx((0.0, 0.0, 1.0)) and d == pytest.approx(-0.02)
    assert table_frame(None, np.zeros((0, 3)))[1] == 0.0
