"""Arm + hand state validity against a cloud, the table and the robot itself (real coal)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import hand_model, kinematics
from stair_grasp.grasp_planner.arm_collision import (
    ArmCollisionChecker,
    TableSlab,
    points_above_table,
    points_outside,
    split_table,
    table_halfspace,
    table_slab,
)

TABLE = np.array([0.0, 0.0, 1.0, 0.10])  # top at z = -0.10


def palm_at(q: np.ndarray) -> np.ndarray:
    return np.asarray(model.fk_palm(model.arm_model(0.0, 0.6), q).homogeneous)


def blob(centre: np.ndarray, radius: float = 0.01, n: int = 200) -> np.ndarray:
    rng = np.random.default_rng(0)
    return centre + rng.uniform(-radius, radius, (n, 3))


def test_ready_pose_is_free_in_an_empty_scene_above_the_table() -> None:
    checker = ArmCollisionChecker(None, TABLE, 0.0, 0.6)
    assert checker.is_valid(params.WAM_READY)
    assert checker.why_invalid(params.WAM_READY) == ""
    assert checker.checks == 1


def test_joint_limits_are_invalid_and_named() -> None:
    checker = ArmCollisionChecker(None, None, 0.0, 0.6)
    q = params.WAM_READY.copy()
    q[3] = params.WAM_UPPER[3] + 0.1
    assert not checker.is_valid(q)
    assert "J4" in checker.why_invalid(q)


def test_cloud_in_front_of_the_palm_collides_with_the_hand() -> None:
    q = params.WAM_READY
    T = palm_at(q)
    pts = blob(T[:3, 3] + T[:3, 2] * 0.005, radius=0.005)
    checker = ArmCollisionChecker(pts, None, 0.0, 0.6)
    assert not checker.is_valid(q)
    assert any(c.second == "scene_hand_cloud" for c in checker.contacts(q))
    # The same cloud left out of the hand's own cloud: nothing else is near it.
    assert ArmCollisionChecker(pts, None, 0.0, 0.6, hand_points=np.zeros((0, 3))).is_valid(q)


def test_cloud_on_the_forearm_collides_with_the_arm_even_when_the_hand_ignores_it() -> None:
    q = params.WAM_READY
    arm = model.arm_model(0.0, 0.6)
    data = arm.createData()
    pin.framesForwardKinematics(arm, data, q)
    elbow = data.oMi[4].translation
    wrist = data.oMi[6].translation
    pts = blob((elbow + wrist) / 2, radius=0.01)
    checker = ArmCollisionChecker(pts, None, 0.0, 0.6, hand_points=np.zeros((0, 3)))
    assert not checker.is_valid(q)
    assert all(c.second == "scene_cloud" for c in checker.contacts(q))


def test_padding_keeps_the_robot_that_far_from_the_cloud() -> None:
    q = params.WAM_READY
    T = palm_at(q)
    pts = blob(T[:3, 3] + T[:3, 2] * 0.03, radius=0.002)  # 3 cm out from the palm's centre
    gap = 0.03 - 0.002 - 0.01  # less a voxel
    assert ArmCollisionChecker(pts, None, 0.0, 0.6, padding=gap / 3).is_valid(q)
    assert not ArmCollisionChecker(pts, None, 0.0, 0.6, padding=0.035).is_valid(q)


def test_table_above_the_hand_collides_but_never_the_base() -> None:
    q = params.WAM_READY
    z = palm_at(q)[2, 3]
    high = np.array([0.0, 0.0, 1.0, -(z + 0.05)])
    checker = ArmCollisionChecker(None, high, 0.0, 0.6)
    assert not checker.is_valid(q)
    names = {c.first for c in checker.contacts(q)}
    assert all(c.second == "scene_table" for c in checker.contacts(q))
    assert not names & {"base_link_0", "wam_link1_0"}


def test_some_folded_configurations_collide_with_the_robot_itself() -> None:
    checker = ArmCollisionChecker(None, None, 0.0, 0.6)
    rng = np.random.default_rng(1)
    qs = rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (400, 7))
    invalid = [q for q in qs if not checker.is_valid(q)]
    assert 0 < len(invalid) < len(qs) / 2
    contacts = checker.contacts(invalid[0])
    assert contacts and not any(c.second.startswith("scene_") for c in contacts)


def test_motion_through_an_obstacle_is_invalid_though_its_ends_are_free() -> None:
    a, b = params.WAM_READY.copy(), params.WAM_READY.copy()
    a[0], b[0] = -0.6, 0.6
    pts = blob(palm_at(params.WAM_READY)[:3, 3], radius=0.02)
    checker = ArmCollisionChecker(pts, None, 0.0, 0.6)
    assert checker.is_valid(a) and checker.is_valid(b)
    assert not checker.motion_valid(a, b)
    c = a.copy()
    c[0] = -1.0  # turning away from it
    assert checker.motion_valid(a, c)


def test_points_outside_a_palm_box_and_above_the_table() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.0]
    pts = np.array([[0.5, 0.0, 0.01], [0.5, 0.0, 0.2], [0.5, 0.0, -0.095], [0.5, 0.0, -0.05]])
    kept = points_outside(pts, T, np.array([-0.05, -0.05, -0.02]), np.array([0.05, 0.05, 0.02]))
    np.testing.assert_array_equal(kept, pts[1:])
    np.testing.assert_array_equal(points_above_table(pts, TABLE, 0.01), pts[[0, 1, 3]])


@pytest.mark.parametrize("plane", [np.zeros(4), np.array([0.0, 0.0, 1.0]), np.full(4, np.nan)])
def test_bad_table_planes_are_refused(plane: np.ndarray) -> None:
    with pytest.raises(ValueError):
        table_halfspace(plane)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError):
        ArmCollisionChecker(None, None, 0.0, 0.6, padding=-0.01)
    with pytest.raises(ValueError):
        ArmCollisionChecker(np.zeros((3, 2)), None, 0.0, 0.6)
    with pytest.raises(ValueError):
        ArmCollisionChecker(None, None, 4.0, 0.6)


def test_points_on_the_robot_are_found() -> None:
    q = params.WAM_READY
    T = palm_at(q)
    arm = model.arm_model(0.0, 0.6)
    data = arm.createData()
    pin.framesForwardKinematics(arm, data, q)
    forearm = (data.oMi[4].translation + data.oMi[6].translation) / 2
    on_palm = blob(T[:3, 3] - T[:3, 2] * 0.04, radius=0.02)  # inside the palm box
    on_forearm = blob(forearm, radius=0.02)
    away = blob(T[:3, 3] + np.array([0.0, 0.0, -0.3]), radius=0.02)  # 30 cm below the palm
    checker = ArmCollisionChecker(None, None, 0.0, 0.6)
    mask = checker.on_robot(np.concatenate([on_palm, on_forearm, away]), q, margin=0.01)
    assert mask[: 2 * len(on_palm)].all() and not mask[2 * len(on_palm) :].any()


def test_the_self_filter_finds_what_testing_every_point_against_every_shape_finds() -> None:
    rng = np.random.default_rng(7)
    checker = ArmCollisionChecker(None, None, np.pi, np.pi / 2)
    geom = model.arm_collision_model(np.pi, np.pi / 2)
    arm = model.arm_model(np.pi, np.pi / 2)
    data, geom_data = arm.createData(), pin.GeometryData(geom)
    for _ in range(5):
        q = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
        pts = rng.uniform([-0.6, -1.0, -0.6], [1.2, 1.0, 1.4], (20000, 3))
        pin.updateGeometryPlacements(arm, data, geom, geom_data, q)
        expected = np.zeros(len(pts), dtype=bool)
        for obj, placement in zip(geom.geometryObjects, geom_data.oMg, strict=True):
            local = (pts - placement.translation) @ placement.rotation
            shape = obj.geometry
            if hasattr(shape, "halfSide"):
                expected |= np.all(np.abs(local) <= shape.halfSide + 0.02, axis=1)
            else:
                radial = np.hypot(local[:, 0], local[:, 1]) <= shape.radius + 0.02
                expected |= radial & (np.abs(local[:, 2]) <= shape.halfLength + 0.02)
        found = checker.on_robot(pts, q, margin=0.02)
        assert expected.any() and np.array_equal(found, expected)


def test_the_hand_may_come_closer_to_the_table_than_the_arm() -> None:
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # palm +z down
    T[:3, 3] = [0.55, 0.0, 0.0]  # fingertips about 10 cm lower, the shoulder well above
    q, found = kinematics.choose_solution(*kinematics.ik_palm(T), reference=params.WAM_READY)
    assert found[0]
    lowest = T[2, 3] - hand_model.fingertip_reach(0.6)
    table = np.array([0.0, 0.0, 1.0, -(lowest - 0.008)])  # 8 mm below the fingertips
    assert not ArmCollisionChecker(None, table, 0.0, 0.6).is_valid(q[0])
    assert ArmCollisionChecker(None, table, 0.0, 0.6, hand_table_padding=0.0).is_valid(q[0])
    touching = np.array([0.0, 0.0, 1.0, -(lowest + 0.002)])
    assert not ArmCollisionChecker(None, touching, 0.0, 0.6, hand_table_padding=0.0).is_valid(q[0])
    assert ArmCollisionChecker(None, touching, 0.0, 0.6, hand_on_table=False).is_valid(q[0])


def table_points(x: tuple[float, float], y: tuple[float, float], z: float, n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    return np.c_[rng.uniform(*x, n), rng.uniform(*y, n), np.full(n, z)]


def test_the_table_slab_spans_the_points_on_its_plane_plus_a_margin() -> None:
    on = table_points((0.3, 0.9), (-0.4, 0.4), -0.10, 3000)
    noisy = on + np.array([0.0, 0.0, 0.012])  # within the band, above the top
    wide = table_points((-0.5, 1.5), (-1.0, 1.0), -0.07, 500)  # 3 cm up: objects, not table
    slab = table_slab(TABLE, np.concatenate([on, noisy, wide]), margin=0.05, depth=0.3)
    assert slab is not None
    corners = slab.top_corners
    np.testing.assert_allclose(corners[:, 2], -0.10, atol=1e-9)
    np.testing.assert_allclose(corners[:, :2].min(axis=0), [0.25, -0.45], atol=2e-3)
    np.testing.assert_allclose(corners[:, :2].max(axis=0), [0.95, 0.45], atol=2e-3)
    np.testing.assert_allclose(slab.half_extents[2], 0.15)
    np.testing.assert_allclose(slab.pose[:3, 3], [0.6, 0.0, -0.25], atol=2e-3)
    assert table_slab(TABLE, wide) is None  # nothing on the plane: extent unknown


def test_a_tilted_table_slab_has_its_top_on_the_plane() -> None:
    n = np.array([0.1, -0.05, 1.0]) / np.linalg.norm([0.1, -0.05, 1.0])
    plane = np.array([*n, 0.1])
    flat = table_points((0.3, 0.9), (-0.4, 0.4), 0.0, 1000)
    on = flat - np.outer(flat @ n + 0.1, n)  # projected onto the plane
    slab = table_slab(plane, on)
    assert slab is not None
    np.testing.assert_allclose(slab.top_corners @ n + 0.1, 0.0, atol=1e-9)
    np.testing.assert_allclose(slab.pose[:3, 2], n, atol=1e-12)
    with pytest.raises(ValueError):
        table_slab(np.zeros(4), on)


def test_the_folded_home_pose_is_free_beside_a_table_but_not_over_a_half_space() -> None:
    # The folded elbow lies behind the shoulder and below the table's top, not over the table.
    slab = table_slab(TABLE, table_points((0.25, 1.05), (-0.6, 0.6), -0.10, 4000))
    assert ArmCollisionChecker(None, slab, 0.0, 0.3).why_invalid(params.WAM_HOME) == ""
    plane = ArmCollisionChecker(None, TABLE, 0.0, 0.3)
    assert {c.second for c in plane.contacts(params.WAM_HOME)} == {"scene_table"}


def test_links_in_or_under_the_table_slab_collide() -> None:
    slab = table_slab(TABLE, table_points((0.25, 1.05), (-0.6, 0.6), -0.10, 4000))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # palm +z down
    for z in (-0.08, -0.25):  # fingertips 6 cm into the top; the palm under the top
        T[:3, 3] = [0.55, 0.0, z]
        q, found = kinematics.choose_solution(*kinematics.ik_palm(T), reference=params.WAM_READY)
        assert found[0]
        checker = ArmCollisionChecker(None, slab, 0.0, 0.6, hand_table_padding=0.0)
        assert not checker.is_valid(q[0])
        assert any(c.second == "scene_table" for c in checker.contacts(q[0]))


def test_split_table_keeps_what_stands_on_the_table_and_makes_the_table_a_slab() -> None:
    top = table_points((0.3, 0.9), (-0.4, 0.4), -0.10, 3000)
    cube = np.random.default_rng(2).uniform([0.5, -0.05, -0.08], [0.6, 0.05, 0.0], (500, 3))
    above, table = split_table(np.r_[top, cube], TABLE)
    assert isinstance(table, TableSlab) and np.array_equal(above, cube)
    assert np.allclose(table.top_corners[:, 2], -0.10)
    above, table = split_table(cube, TABLE)  # no point on the plane: the plane itself
    assert not isinstance(table, TableSlab) and np.array_equal(table, TABLE)
