"""Motion planning for grasps in a small tabletop scene (real OMPL, Pinocchio and coal)."""

from __future__ import annotations

import itertools
import os
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from stair_grasp.common.imaging import look_at
from stair_grasp.common.robot import model, params
from stair_grasp.grasp_planner import kinematics, timing
from stair_grasp.grasp_planner.arm_collision import (
    ArmCollisionChecker,
    points_above_table,
    table_slab,
)
from stair_grasp.grasp_planner.errors import SettingsError
from stair_grasp.grasp_planner.motion import MotionError, MotionPlanner, MotionSettings, palm_matrix
from stair_grasp.schemas import Grasp, MotionPlan, MotionRequest, Pose

TABLE = np.array([0.0, 0.0, 1.0, 0.10])  # top at z = -0.10
OBJECT_CENTRE = np.array([0.6, 0.0, -0.05])  # a 6 x 6 x 10 cm box standing on the table
DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # palm +z pointing down
NAMES = ["pre_grasp", "approach", "lift", "place", "retreat", "return"]


def box_surface(
    rng: np.random.Generator, centre: np.ndarray, size: np.ndarray, n: int
) -> np.ndarray:
    pts = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 3, n)
    pts[np.arange(n), face] = np.sign(rng.uniform(-1, 1, n)) * size[face] / 2
    return np.asarray(pts + centre)


def tabletop() -> np.ndarray:
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(0.25, 1.05, 4000), rng.uniform(-0.6, 0.6, 4000), np.full(4000, -0.1)]
    obj = box_surface(rng, OBJECT_CENTRE, np.array([0.06, 0.06, 0.10]), 2000)
    return np.concatenate([table, obj])


def top_grasp(
    rank: int = 1, height: float = 0.06, joints: np.ndarray | None = None, preshape: float = 0.6
) -> Grasp:
    position = np.array([OBJECT_CENTRE[0], OBJECT_CENTRE[1], height])
    return Grasp(
        rank=rank,
        score=0.9,
        palm_pose=Pose(position=position, quaternion=DOWN),
        spread=0.0,
        preshape=preshape,
        joints=joints,
    )


@pytest.fixture(scope="module")
def planner() -> MotionPlanner:
    p = MotionPlanner()
    p.set_scene(tabletop(), TABLE, key="tabletop")
    return p


def request(
    *grasps: Grasp, planner: str = "prm", start: np.ndarray = params.WAM_READY
) -> MotionRequest:
    return MotionRequest(request_id="r", grasps=list(grasps), start=start, planner=planner)


def palm(q: np.ndarray) -> np.ndarray:
    return np.asarray(model.fk_palm(model.arm_model(), q).homogeneous)


@pytest.mark.parametrize("which", ["prm", "rrtconnect"])
def test_a_top_grasp_gets_every_segment(planner: MotionPlanner, which: str) -> None:
    grasp = top_grasp(height=0.03)  # the open fingers reach down past the box's top
    plan = planner.plan(request(grasp, planner=which))
    assert plan.reason == "" and plan.rejections == [] and plan.grasp == grasp
    seg = {s.name: s.positions for s in plan.segments}
    assert [s.name for s in plan.segments] == NAMES
    np.testing.assert_allclose(seg["pre_grasp"][0], params.WAM_READY, atol=1e-9)
    for a, b in [("pre_grasp", "approach"), ("approach", "lift"), ("lift", "place")]:
        np.testing.assert_allclose(seg[a][-1], seg[b][0], atol=1e-9)
    np.testing.assert_allclose(seg["return"][-1], params.WAM_READY, atol=1e-9)
    np.testing.assert_allclose(seg["retreat"], seg["approach"][::-1], atol=1e-9)

    # The approach comes in along the palm's +z, from at least 5 cm back, to the grasp pose.
    T = palm_matrix(grasp)
    ends = palm(seg["approach"][-1])
    np.testing.assert_allclose(ends[:3, 3], T[:3, 3], atol=1e-6)
    np.testing.assert_allclose(ends[:3, :3], T[:3, :3], atol=1e-6)
    along = np.array([palm(q)[:3, 3] - T[:3, 3] for q in seg["approach"]])
    offsets = along @ T[:3, 2]
    # Samples between IK waypoints (1 cm apart) are joint-space blends: off the line by < 0.1 mm.
    np.testing.assert_allclose(along - offsets[:, None] * T[:3, 2], 0.0, atol=1e-4)
    assert offsets[0] <= -params.APPROACH_DISTANCE + 1e-9 and np.all(np.diff(offsets) >= -1e-9)

    # The lift goes straight up by the requested height, the hand's orientation kept.
    top = palm(seg["lift"][-1])
    np.testing.assert_allclose(top[:3, 3], T[:3, 3] + [0.0, 0.0, 0.20], atol=1e-6)
    np.testing.assert_allclose(top[:3, :3], T[:3, :3], atol=1e-6)

    # Every sample of the transit is free of the whole cloud, the table and the robot itself.
    exact = ArmCollisionChecker(tabletop(), TABLE, 0.0, 0.6, padding=0.0)
    assert all(exact.is_valid(q) for q in seg["pre_grasp"])
    # At the grasp the open fingers come within the padding of the object: only leaving the
    # object out of the hand's cloud lets the grasp through.
    padded = ArmCollisionChecker(tabletop(), TABLE, 0.0, 0.6)
    assert not padded.is_valid(seg["approach"][-1])
    assert any(c.second == "scene_hand_cloud" for c in padded.contacts(seg["approach"][-1]))

    for s in plan.segments:
        v = np.diff(s.positions, axis=0) / np.diff(s.times)[:, None]
        assert np.all(np.abs(v) <= params.WAM_MAX_VELOCITY * (1 + 1e-6)), s.name


def test_a_pinch_descends_along_its_approach_slowly_and_lifts_from_there(
    planner: MotionPlanner,
) -> None:
    grasp = replace(top_grasp(height=0.03), descent=0.025)
    plan = planner.plan(request(grasp))
    assert plan.reason == "" and plan.grasp == grasp
    names = [s.name for s in plan.segments]
    assert names == ["pre_grasp", "approach", "descent", "lift", "place", "ascent", "retreat",
                     "return"]  # fmt: skip
    seg = {s.name: s for s in plan.segments}
    chain = ["pre_grasp", "approach", "descent", "lift", "place", "ascent", "retreat"]
    for a, b in itertools.pairwise(chain):
        np.testing.assert_allclose(seg[a].positions[-1], seg[b].positions[0], atol=1e-9)
    T = palm_matrix(grasp)
    bottom = palm(seg["descent"].positions[-1])
    np.testing.assert_allclose(bottom[:3, 3], T[:3, 3] + 0.025 * T[:3, 2], atol=1e-6)
    np.testing.assert_allclose(palm(seg["lift"].positions[-1])[:3, 3], bottom[:3, 3] + [0, 0, 0.2],
                               atol=1e-6)  # fmt: skip
    d = seg["descent"]  # 2.5 cm at 6 cm/s on average, starting and ending at rest
    assert d.times[-1] == pytest.approx(0.025 / MotionSettings().descent_speed)
    depth = [(palm(q)[:3, 3] - T[:3, 3]) @ T[:3, 2] for q in d.positions]
    assert np.all(np.diff(depth) >= -1e-9)
    assert depth[1] - depth[0] < 0.2 * (depth[len(depth) // 2 + 1] - depth[len(depth) // 2])


def _slowest_joint_time(positions: np.ndarray) -> float:
    """A lower bound on a segment's duration: the slowest joint's rest-to-rest time over its own
    path length, at the velocity limit and the share of the acceleration limit the timing uses."""
    length = np.abs(np.diff(positions, axis=0)).sum(axis=0)
    v, a = params.WAM_MAX_VELOCITY, timing.ACCELERATION_SHARE * params.WAM_MAX_ACCELERATION
    t = np.where(length > v * v / a, length / v + v / a, 2 * np.sqrt(length / a))
    return float(t.max())


def test_the_segments_run_about_as_fast_as_their_slowest_joint_allows(
    planner: MotionPlanner,
) -> None:
    # The approach and the lift are IK lines that bend a little at every centimetre; the timing
    # must not creep along them (timed as polylines, they took 1.7 and 1.9 times this bound).
    plan = planner.plan(request(top_grasp(height=0.03)))
    for seg in plan.segments[:3]:
        bound = _slowest_joint_time(seg.positions)
        assert bound <= seg.times[-1] <= 1.1 * bound, seg.name
    seg = {s.name: s.positions for s in plan.segments}
    assert np.ptp(seg["approach"][:, 2]) == 0.0 and np.ptp(seg["lift"][:, 2]) == 0.0  # J3 held


def test_fallback_drops_grasps_and_records_why(planner: MotionPlanner) -> None:
    unreachable = Grasp(
        rank=1,
        score=0.95,
        palm_pose=Pose(position=np.array([2.0, 0.0, 0.0]), quaternion=DOWN),
        spread=0.0,
        preshape=0.6,
    )
    inside = top_grasp(rank=2, height=-0.03)  # the palm inside the object
    good = top_grasp(rank=3)
    plan = planner.plan(request(good, inside, unreachable))  # tried by rank, not by order given
    assert plan.grasp == good
    assert len(plan.rejections) == 2
    assert plan.rejections[0] == "grasp 1: no IK for the grasp pose"
    assert plan.rejections[1].startswith("grasp 2: ")
    assert plan.rejections[1] == "grasp 2: the hand collides with the scene at the grasp"


def test_no_grasp_planned_gives_a_reason(planner: MotionPlanner) -> None:
    inside = top_grasp(rank=1, height=-0.03)
    plan = planner.plan(request(inside))
    assert plan.grasp is None and plan.segments == []
    assert plan.reason == "no grasp could be planned" and len(plan.rejections) == 1
    assert planner.plan(request()).reason == "no grasps to plan"


def test_the_grasps_own_joints_are_kept(planner: MotionPlanner) -> None:
    T = palm_matrix(top_grasp())
    q, found = kinematics.choose_solution(*kinematics.ik_palm(T), reference=params.WAM_READY)
    assert found[0]
    plan = planner.plan(request(top_grasp(joints=q[0])))
    assert plan.grasp is not None
    approach = next(s for s in plan.segments if s.name == "approach")
    np.testing.assert_allclose(approach.positions[-1], q[0], atol=1e-9)

    wrong = q[0] + 0.3
    plan = planner.plan(request(top_grasp(joints=wrong)))
    assert plan.rejections == ["grasp 1: its joints do not put the palm at its pose"]
    beyond = q[0].copy()
    beyond[3] = params.WAM_UPPER[3] + 0.2
    unknown = np.full(7, np.nan)
    plan = planner.plan(
        request(top_grasp(rank=1, joints=beyond), top_grasp(rank=2, joints=unknown))
    )
    assert plan.rejections == [
        "grasp 1: its joints are outside the joint limits",
        "grasp 2: its joints are not finite",
    ]


def test_prm_keeps_its_roadmap_until_the_scene_changes() -> None:
    p = MotionPlanner()
    cloud = tabletop()
    p.set_scene(cloud, TABLE, key=1)
    assert p.plan(request(top_grasp())).grasp is not None
    p.set_scene(cloud, TABLE, key=1)
    # A hand shape within the grid step of the first shares its roadmap.
    assert p.plan(request(top_grasp(preshape=0.61))).grasp is not None
    first, second = p.queries
    assert second.milestones >= first.milestones + 2  # the new start and goal join the old ones
    assert p.transit_checks > 0
    p.set_scene(cloud, TABLE, key=2)  # a new scene drops the roadmaps with their checkers
    assert p.scene_key == 2 and p.transit_checks == 0
    assert p.plan(request(top_grasp())).grasp is not None


def test_a_start_outside_the_limits_is_refused(planner: MotionPlanner) -> None:
    start = params.WAM_READY.copy()
    start[3] = params.WAM_UPPER[3] + 0.5
    plan = planner.plan(request(top_grasp(), start=start))
    assert plan.grasp is None and "J4" in plan.reason


def test_a_start_in_collision_is_a_rejection(planner: MotionPlanner) -> None:
    T = palm_matrix(top_grasp(height=-0.03))
    q, _ = kinematics.choose_solution(*kinematics.ik_palm(T), reference=params.WAM_READY)
    plan = planner.plan(request(top_grasp(), start=q[0]))
    assert plan.grasp is None
    assert plan.rejections[0].startswith("grasp 1: the start collides: ")


def test_planning_needs_a_scene_and_a_known_planner() -> None:
    p = MotionPlanner()
    assert p.plan(request(top_grasp())).reason == "no scene to plan in"
    p.set_scene(tabletop(), TABLE, key=0)
    with pytest.raises(MotionError):
        p.plan_grasp(params.WAM_READY, top_grasp(), planner="rrt*")
    with pytest.raises(MotionError):
        p.set_scene(np.zeros((4, 2)), TABLE, key=1)
    holes = np.concatenate([tabletop(), np.full((3, 3), np.nan)])  # missing returns are dropped
    p.set_scene(holes, TABLE, key=3)
    assert p.plan(request(top_grasp(), planner="rrtconnect")).grasp is not None
    with pytest.raises(MotionError):
        p.set_scene(tabletop(), np.zeros(4), key=2)


def test_plans_are_messages(planner: MotionPlanner) -> None:
    from stair_grasp.schemas import decode_as, encode

    plan = planner.plan(request(top_grasp(), planner="rrtconnect"))
    back = decode_as(encode(plan), MotionPlan)
    assert [s.name for s in back.segments] == NAMES


def test_a_shelf_over_the_object_blocks_the_approach() -> None:
    rng = np.random.default_rng(3)
    shelf = np.c_[rng.uniform(0.4, 0.8, 3000), rng.uniform(-0.25, 0.25, 3000), np.full(3000, 0.15)]
    p = MotionPlanner()
    p.set_scene(np.concatenate([tabletop(), shelf]), TABLE, key="shelf")
    plan = p.plan(request(top_grasp()))
    assert plan.grasp is None
    assert plan.rejections[0].startswith("grasp 1: the hand is clear of the scene only ")


def test_the_robots_own_points_are_cleared_at_its_joints() -> None:
    T = palm(params.WAM_READY)
    seen_hand = T[:3, 3] - T[:3, 2] * 0.04 + np.random.default_rng(4).uniform(-0.02, 0.02, (300, 3))
    cloud = np.concatenate([tabletop(), seen_hand])
    p = MotionPlanner()
    p.set_scene(cloud, TABLE, key="raw")
    plan = p.plan(request(top_grasp(), planner="rrtconnect"))
    assert plan.rejections[0].startswith("grasp 1: the start collides: ")
    p.set_scene(cloud, TABLE, key="cleared", arm_joints=params.WAM_READY)
    assert p.plan(request(top_grasp(), planner="rrtconnect")).grasp is not None


def test_a_spread_a_hair_beyond_pi_is_planned(planner: MotionPlanner) -> None:
    g = top_grasp()
    edge = Grasp(
        rank=1, score=0.5, palm_pose=g.palm_pose, spread=float(np.pi) + 1e-10, preshape=0.6
    )
    assert planner.plan(request(edge, planner="rrtconnect")).grasp == edge


@pytest.fixture(scope="module")
def simulated_tabletop() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ToF camera's cloud (N, 3) in `base` of a simulated box on the simulator's table (seen
    from the mast, as the simulator renders it), the table's plane and the box's top centre."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from stair_grasp.simulator import scenes, sensors

    scene = scenes.single_object_scene(3, classes=("box",))
    world = scenes.build_spec(scene).compile()
    data = mujoco.MjData(world)
    mujoco.mj_forward(world, data)
    T = look_at(sensors.MAST_TOF_POSITION, sensors.LOOK_AT)
    camera = sensors.ToFCamera(world, T)
    try:
        z = camera.capture(data).depth.astype(float)
    finally:
        camera.close()
    K = camera.settings.intrinsics.K
    u, v = np.meshgrid(np.arange(z.shape[1]), np.arange(z.shape[0]))
    local = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1)[z > 0]
    cloud = local @ T[:3, :3].T + T[:3, 3]
    xy = np.array(scene.objects[0].position[:2])
    on_box = cloud[np.linalg.norm(cloud[:, :2] - xy, axis=1) < 0.1]
    plane = np.array([0.0, 0.0, 1.0, -scene.table.top_z])
    return cloud, plane, np.array([*xy, on_box[:, 2].max()])


def over_the_box(top: np.ndarray, spread: float = 0.0) -> Grasp:
    """A palm-down grasp 3 cm over the top of the simulated box."""
    return Grasp(
        rank=1,
        score=0.9,
        palm_pose=Pose(position=top + np.array([0.0, 0.0, 0.03]), quaternion=DOWN),
        spread=spread,
        preshape=0.3,
    )


def test_a_plan_from_the_folded_home_pose_in_a_simulated_scene(
    simulated_tabletop: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    cloud, plane, top = simulated_tabletop
    p = MotionPlanner()
    p.set_scene(cloud, plane, key="sim", arm_joints=params.WAM_HOME)
    grasp = over_the_box(top)
    plan = p.plan(request(grasp, start=params.WAM_HOME))
    assert plan.reason == "" and plan.rejections == [] and plan.grasp == grasp
    assert [s.name for s in plan.segments] == NAMES
    transit = plan.segments[0].positions
    np.testing.assert_allclose(transit[0], params.WAM_HOME, atol=1e-9)
    # The folded start is below the table's top, behind it: a plane without edges refuses it.
    slab = table_slab(plane, cloud)
    assert slab is not None and slab.top_corners[:, 0].min() > 0.15
    exact = ArmCollisionChecker(points_above_table(cloud, plane, 0.01), slab, 0.0, 0.3, padding=0)
    assert all(exact.is_valid(q) for q in transit)
    assert not ArmCollisionChecker(None, plane, 0.0, 0.3).is_valid(params.WAM_HOME)


def test_a_start_that_hits_the_simulated_table_is_refused(
    simulated_tabletop: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    cloud, plane, top = simulated_tabletop
    p = MotionPlanner()
    p.set_scene(cloud, plane, key="sim")
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # palm down, the fingers 5 cm into the table top
    T[:3, 3] = [top[0], top[1] + 0.2, -0.10 + 0.07]
    q, found = kinematics.choose_solution(*kinematics.ik_palm(T), reference=params.WAM_READY)
    assert found[0]
    grasp = over_the_box(top)
    plan = p.plan(request(grasp, start=q[0]))
    assert plan.grasp is None
    assert plan.rejections[0].startswith("grasp 1: the start collides: ")
    assert "scene_table" in plan.rejections[0]


def test_the_transit_is_checked_with_the_start_hand_the_rest_with_the_grasps(
    simulated_tabletop: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    # At the folded home pose a spread hand puts F2 into the J2 housing: the hand, open and
    # closed together at the start, preshapes at the pre-grasp.
    cloud, plane, top = simulated_tabletop
    p = MotionPlanner()
    p.set_scene(cloud, plane, key="sim", arm_joints=params.WAM_HOME)
    grasp = over_the_box(top, spread=1.5)
    refused = p.plan(request(grasp, start=params.WAM_HOME))
    assert refused.grasp is None
    assert refused.rejections[0].startswith("grasp 1: the start collides: wam_link2_0 vs bh_f2")

    hand = np.array([0.0, 0.0])
    plan = p.plan(replace(request(grasp, start=params.WAM_HOME), start_hand=hand))
    assert plan.reason == "" and plan.grasp == grasp
    seg = {s.name: s.positions for s in plan.segments}
    slab = table_slab(plane, cloud)
    scene = points_above_table(cloud, plane, 0.01)
    start_hand = ArmCollisionChecker(scene, slab, 0.0, 0.0, padding=0)
    grasp_hand = ArmCollisionChecker(scene, slab, 1.5, 0.3, padding=0)
    assert all(start_hand.is_valid(q) for q in seg["pre_grasp"])
    assert grasp_hand.is_valid(seg["pre_grasp"][-1])  # the hand preshapes there
    assert not grasp_hand.is_valid(seg["pre_grasp"][0])

    bad = p.plan(replace(request(grasp, start=params.WAM_HOME), start_hand=np.array([0.0, 9.0])))
    assert bad.grasp is None and "start hand's preshape" in bad.reason


@pytest.mark.parametrize(
    "bad",
    [{"descent_speed": 0.0}, {"dt": -0.01}, {"max_velocity": (1.0,) * 6}, {"goal_stride": 0}],
)
def test_settings_no_motion_can_be_timed_with_are_refused(bad: dict[str, Any]) -> None:
    with pytest.raises(SettingsError, match="motion"):
        MotionSettings(**bad)
