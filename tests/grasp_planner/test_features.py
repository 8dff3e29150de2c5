"""The paper's 19 features on synthetic clouds whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stair_grasp.grasp_planner import features as ft

IDX = {name: k for k, name in enumerate(ft.FEATURE_NAMES)}
C = ft.HAND_CENTRE_DEPTH
#: A table 30 cm below `base`'s origin (the grasp_geometry features, tested on their own, use it).
TABLE = (0.0, 0.0, 1.0, 0.3)


def feats(points: np.ndarray, pose: np.ndarray | None = None, spread=0.0, preshape=0.7):
    T = np.eye(4) if pose is None else pose
    return ft.compute_features(points, T[None], [spread], [preshape], TABLE)[0]


def grid(xs, ys, zs) -> np.ndarray:
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


def test_names_are_the_papers_19_in_three_groups() -> None:
    names = ft.PAPER_FEATURE_NAMES
    assert len(names) == 19 and len(set(names)) == 19
    assert sum(n.startswith("contact_") for n in names) == 3
    assert sum(n.startswith("stability_") for n in names) == 4
    assert sum(n.startswith("force_") for n in names) == 12


def test_an_empty_cloud_gives_no_contact_no_support_and_neutral_axes() -> None:
    f = feats(np.zeros((0, 3)))
    assert f[:3].tolist() == [0.0, 0.0, 0.0]
    assert f[3:7].tolist() == [0.5] * 4
    for r in ("local", "edge"):
        s = [f[IDX[f"force_{r}_s{i}"]] for i in (1, 2, 3)]
        d = [f[IDX[f"force_{r}_d{i}"]] for i in (1, 2, 3)]
        assert s == [0.5] * 3 and d == pytest.approx([0.25, 0.0, 0.25])


def test_contact_is_area_and_does_not_depend_on_density() -> None:
    # a plane through the hand centre, normal to the approach: the sphere cuts a disc of pi r^2
    rng = np.random.default_rng(0)
    half = 14 * ft.FEATURE_VOXEL  # the plane's border on voxel boundaries
    for n in (5000, 20000):
        plane = np.c_[rng.uniform(-half, half, (n, 2)), np.full(n, C)]
        area = feats(plane)[IDX["contact_local"]]
        assert area == pytest.approx(np.pi * 10.0**2, rel=0.05)


def test_grasp_and_edge_regions_hold_what_lies_between_the_fingers() -> None:
    inside = grid([-0.01, 0.01], [-0.02, 0.0, 0.02], [0.03, 0.05])  # between the fingers
    behind = grid([-0.02, 0.02], [0.0], [-0.04])  # behind the palm: local, not edge or grasp
    f_in, f_all = feats(inside), feats(np.r_[inside, behind])
    assert f_in[IDX["contact_grasp"]] == f_in[IDX["contact_edge"]] == f_in[IDX["contact_local"]]
    assert f_in[IDX["contact_local"]] > 0
    assert f_all[IDX["contact_local"]] > f_in[IDX["contact_local"]]
    ratio = f_all[IDX["contact_local"]] / f_in[IDX["contact_local"]]
    assert ratio == pytest.approx((len(inside) + len(behind)) / len(inside))
    assert f_all[IDX["contact_grasp"]] == f_in[IDX["contact_grasp"]]
    assert f_all[IDX["contact_edge"]] == f_in[IDX["contact_edge"]]


def test_points_out_past_the_fingertips_are_local_but_not_edge() -> None:
    far = grid([-0.02, 0.02], [0.0], [C + 0.09])  # 9 cm past the centre: beyond the fingertips
    f = feats(far)
    assert f[IDX["contact_local"]] > 0 and f[IDX["contact_edge"]] == 0.0
    assert f[IDX["contact_grasp"]] == 0.0


def test_stability_is_zero_when_balanced_and_half_when_one_sided() -> None:
    # v = palm x. Beyond the open hand's extent along x (0.045 at spread 0) or inside it.
    _, v_hi = ft._vertical_extent(0.0, 0.7)
    near, out = 0.02, v_hi + 0.02
    balanced = grid([-near, near, -out, out], [0.0], [0.04])
    one_sided = grid([near, out], [0.0], [0.04])
    inner_only = grid([-near, near, near + 0.02], [0.0], [0.04])
    f = feats(balanced)
    assert f[IDX["stability_local_all"]] == 0.0 and f[IDX["stability_local_outside"]] == 0.0
    f = feats(one_sided)
    assert f[IDX["stability_local_all"]] == 0.5 and f[IDX["stability_edge_all"]] == 0.5
    assert f[IDX["stability_local_outside"]] == 0.5
    f = feats(inner_only)  # 2 of 3 above: |1/2 - 2/3|; nothing outside the hand: 1/2
    assert f[IDX["stability_local_all"]] == pytest.approx(1 / 6)
    assert f[IDX["stability_local_outside"]] == 0.5


def _plate(normal_axis: int, radius: float = 0.09, step: float = 0.02) -> np.ndarray:
    """A thin disc of points through the hand centre, its normal along a palm axis."""
    u = np.arange(-radius, radius + 1e-9, step)
    a, b = np.meshgrid(u, u)
    keep = a**2 + b**2 <= radius**2
    disc = np.zeros((keep.sum(), 3))
    others = [k for k in range(3) if k != normal_axis]
    disc[:, others[0]], disc[:, others[1]] = a[keep], b[keep]
    disc[:, 2] += C
    return disc


def test_closing_across_a_plates_thin_side_is_the_ideal_force_feature() -> None:
    f = feats(_plate(normal_axis=1))  # plate normal along h = palm y
    s = [f[IDX[f"force_local_s{i}"]] for i in (1, 2, 3)]
    d = [f[IDX[f"force_local_d{i}"]] for i in (1, 2, 3)]
    assert s == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)
    assert d == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)  # sigma_1 = sigma_2: the ratio is 0


def test_closing_along_a_plates_face_is_penalised() -> None:
    f = feats(_plate(normal_axis=0))  # h lies in the plate
    assert f[IDX["force_local_s3"]] == pytest.approx(0.0, abs=1e-9)
    assert f[IDX["force_local_d3"]] == pytest.approx(1.0)


def test_a_region_of_two_points_has_neutral_axes() -> None:
    f = feats(np.array([[0.0, -0.01, 0.04], [0.0, 0.01, 0.04]]))
    assert f[IDX["force_local_s1"]] == 0.5 and f[IDX["force_edge_d2"]] == 0.0
    assert f[IDX["force_local_d1"]] == 0.25


def test_the_papers_features_move_with_the_hand_and_the_cloud_together() -> None:
    """They are local to the hand (the geometry features after them depend on the table)."""
    rng = np.random.default_rng(3)
    cloud = grid(*[np.arange(-0.08, 0.081, 0.02)] * 2, [0.02, 0.06]) + rng.normal(0, 1e-4, 3)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_matrix()
    pose[:3, 3] = (0.01, 0.0, -0.01)
    move = np.eye(4)
    move[:3, :3] = Rotation.from_euler("zyx", [1.1, 0.4, -0.7]).as_matrix()
    move[:3, 3] = (0.6, -0.1, 0.2)
    before = feats(cloud, pose, spread=np.pi / 3)
    after = feats(cloud @ move[:3, :3].T + move[:3, 3], move @ pose, spread=np.pi / 3)
    paper = len(ft.PAPER_FEATURE_NAMES)
    np.testing.assert_allclose(after[:paper], before[:paper], atol=1e-9)


def test_a_batch_equals_one_candidate_at_a_time() -> None:
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-0.1, 0.1, (3000, 3)) * (1, 1, 0.3) + (0, 0, 0.05)
    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, :3, :3] = Rotation.random(6, random_state=1).as_matrix()
    poses[:, :3, 3] = rng.normal(0, 0.02, (6, 3))
    spreads, preshapes = [0, 1, 0, 2, 0, 1], [0.7, 0.7, 1.1, 0.35, 0.7, 0.7]
    batch = ft.compute_features(cloud, poses, spreads, preshapes, TABLE)
    single = [
        ft.compute_features(cloud, p[None], [s], [q], TABLE)[0]
        for p, s, q in zip(poses, spreads, preshapes, strict=True)
    ]
    np.testing.assert_allclose(batch, np.array(single))
    assert batch.shape == (6, len(ft.FEATURE_NAMES)) and batch.dtype == np.float64


@pytest.mark.parametrize(
    ("points", "poses", "spreads", "preshapes"),
    [
        (np.zeros((5, 2)), np.eye(4)[None], [0.0], [0.7]),
        (np.full((5, 3), np.nan), np.eye(4)[None], [0.0], [0.7]),
        (np.zeros((5, 3)), np.eye(4), [0.0], [0.7]),
        (np.zeros((5, 3)), 2 * np.eye(4)[None], [0.0], [0.7]),
        (np.zeros((5, 3)), np.eye(4)[None], [0.0, 1.0], [0.7]),
        (np.zeros((5, 3)), np.eye(4)[None], [4.0], [0.7]),
        (np.zeros((5, 3)), np.eye(4)[None], [0.0], [-0.1]),
    ],
)
def test_bad_input_is_refused(points, poses, spreads, preshapes) -> None:
    with pytest.raises(ValueError):
        ft.compute_features(points, poses, spreads, preshapes, TABLE)


def test_no_candidates_give_an_empty_table() -> None:
    out = ft.compute_features(np.zeros((4, 3)), np.zeros((0, 4, 4)), [], [], TABLE)
    assert out.shape == (0, len(ft.FEATURE_NAMES))


def test_the_grasp_region_count_is_the_hand_models() -> None:
    from stair_grasp.grasp_planner import hand_model

    cloud = grid(*[np.arange(-0.15, 0.151, 0.02)] * 2, np.arange(-0.06, 0.16, 0.02))
    for spread, preshape in ((0.0, 0.35), (np.pi / 3, 1.1)):
        f = feats(cloud, spread=spread, preshape=preshape)
        local = np.linalg.norm(cloud - (0.0, 0.0, C), axis=1) <= ft.LOCAL_RADIUS
        inside = hand_model.points_in_grasp_region(cloud, spread, preshape) & local
        per_point = ft.FEATURE_VOXEL**2 * 1e4  # one point per voxel: a voxel face each
        assert f[IDX["contact_grasp"]] == pytest.approx(inside.sum() * per_point)
        assert f[IDX["contact_local"]] == pytest.approx(local.sum() * per_point)
