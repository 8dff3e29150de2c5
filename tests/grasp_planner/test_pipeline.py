"""The Table 1 pipeline end to end on synthetic clouds: every grasp it returns is re-checked."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from planner_fakes import FittedScorer
from scipy.spatial.transform import Rotation
from synthetic_clouds import TABLE_Z, box_on_table, rod, table

from stair_grasp.common.robot import model
from stair_grasp.grasp_planner import image_points
from stair_grasp.grasp_planner.arm_collision import ArmCollisionChecker
from stair_grasp.grasp_planner.errors import SceneInputError
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.hand_model import HandCollisionChecker
from stair_grasp.grasp_planner.pipeline import STAGES, Planner
from stair_grasp.grasp_planner.scene_input import SceneInput
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.schemas import CameraView

VIEW = np.array([[-0.15, 0.0, 0.62]])


def box_scene(x: float = 0.6) -> SceneInput:
    return SceneInput(points=box_on_table(x), viewpoints=VIEW)


class LowFirst:
    """Scores a grasp the higher the lower the highest point between its fingers."""

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        return np.clip(1.0 - features[:, FEATURE_NAMES.index("grasp_top")] * 5.0, 0.0, 1.0)


def small(mode: str = "mixed") -> PlannerSettings:
    """Fewer points and orientations than the defaults: the tests stay fast."""
    s = PlannerSettings()
    return replace(
        s,
        points=replace(s.points, count=15),
        orientations=replace(s.orientations, per_point=12, mode=mode),
    )


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(small(), scorer=FittedScorer(), point_classifier=None)


def test_box_on_table_gives_checked_ranked_grasps(planner: Planner) -> None:
    scene = box_scene()
    result = planner.plan(scene, "r1", top_k=5)
    assert result.reason == "" and 1 <= len(result.grasps) <= 5
    assert [g.rank for g in result.grasps] == list(range(1, len(result.grasps) + 1))
    assert all(0 <= g.score <= 1 for g in result.grasps)
    # the best-scored (all five here) offered with the object deepest in the hand first
    depths = [g.features["grasp_depth"] for g in result.grasps if g.features["grasp_depth"] > 0]
    assert depths == sorted(depths)
    assert set(STAGES) <= set(result.timings) and result.timings["total"] > 0
    c = result.counts
    assert c["candidates"] >= c["ik"] >= c["collision_free"] >= c["grasps"] == len(result.grasps)
    assert c["points_from_images"] == 0 and c["points"] > 0
    # The rule of conventions.md, checked independently: the box's points and the exact table.
    box_points = scene.points[scene.points[:, 2] > TABLE_Z + 0.001]
    hand = HandCollisionChecker(box_points, np.array([[0.0, 0.0, 1.0, TABLE_Z]]))
    arm = model.arm_model()
    for g in result.grasps:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(g.palm_pose.quaternion).as_matrix()
        T[:3, 3] = g.palm_pose.position
        assert not hand.collides(T, g.spread, g.preshape)
        assert hand.approach_clear(T, g.spread, g.preshape)
        assert g.joints is not None
        assert np.allclose(model.fk_palm(arm, g.joints).homogeneous, T, atol=1e-6)
        free = ArmCollisionChecker(
            scene.points,
            None,
            g.spread,
            g.preshape,
            hand_points=np.zeros((0, 3)),
            padding=planner.settings.fingers.arm_clearance,
        )
        assert free.is_valid(g.joints)
        assert set(g.features) == set(FEATURE_NAMES)
        # the grasp is at the box, not somewhere on the table
        assert np.linalg.norm(T[:2, 3] - [0.6, 0.0]) < 0.2
    json = result.to_json()
    assert json["frame_id"] == "base" and len(json["grasps"]) == len(result.grasps)


def test_hand_only_has_no_joints(planner: Planner) -> None:
    result = planner.plan(box_scene(), "r2", hand_only=True, top_k=3)
    assert result.grasps and all(g.joints is None for g in result.grasps)
    assert result.to_json()["grasps"][0]["joints"] is None


def test_a_cloud_without_depth_images_is_seen_through_views_rendered_from_it(
    planner: Planner,
) -> None:
    """Views rendered from the cloud's viewpoint hide the box's far side, so some candidates
    reach into space no camera saw (without them, every hand_hidden would be 0)."""
    result = planner.plan(box_scene(), "r2", hand_only=True, top_k=200)
    hidden = np.array([g.features["hand_hidden"] for g in result.grasps])
    assert len(hidden) > 10
    assert 0.0 < hidden.max() < 1.0 and (hidden == 0.0).any()


def test_hands_more_hidden_than_max_hidden_are_dropped() -> None:
    """The same box: with max_hidden 0.1 (the default) no held grasp returned reaches farther
    into unseen space, and the rest are counted; with 0, none at all does."""
    every = Planner(
        replace(small(), max_hidden=1.0), scorer=FittedScorer(), point_classifier=None
    ).plan(box_scene(), "r4", hand_only=True, top_k=200)
    for limit in (0.1, 0.0):
        settings = replace(small(), max_hidden=limit)
        result = Planner(settings, scorer=FittedScorer(), point_classifier=None).plan(
            box_scene(), "r5", hand_only=True, top_k=200
        )
        hidden = np.array([g.features["hand_hidden"] for g in result.grasps])
        assert len(hidden) and hidden.max() <= limit
        assert result.counts["rejected_hidden"] == len(every.grasps) - len(result.grasps) > 0


def test_held_grasps_of_the_standing_box_come_before_those_of_the_rod_lying_flat() -> None:
    """A box and a rod lying flat, scored the lower the better (by score alone): with
    standing_first every grasp whose grasp_top is above the pinch's max_top (the box's) is
    offered before every other; without, the rod's come first."""
    points = np.r_[box_on_table(0.6), rod((0.6, 0.2), (1.0, 0.0))]
    scene = SceneInput(points=points, viewpoints=VIEW)
    flat_top = PlannerSettings().pinch.max_top
    orders = []
    for first in (True, False):
        settings = replace(small(), standing_first=first, deep_first=0)
        result = Planner(settings, scorer=LowFirst(), point_classifier=None).plan(
            scene, "r6", hand_only=True, top_k=200
        )
        orders.append([g.features["grasp_top"] > flat_top for g in result.grasps])
    standing, by_score = orders
    assert any(standing) and not all(standing)
    assert standing == sorted(standing, reverse=True)
    assert by_score == sorted(by_score)


def test_a_bare_cloud_is_seen_from_where_its_camera_most_likely_stood(planner: Planner) -> None:
    """No viewpoint, no table plane, no views: the planner estimates the viewpoint, so normals
    face it and rendered views hide the box's far side."""
    result = planner.plan(SceneInput(points=box_on_table()), "r3", hand_only=True, top_k=200)
    hidden = np.array([g.features["hand_hidden"] for g in result.grasps])
    assert len(hidden) > 10
    assert 0.0 < hidden.max() < 1.0 and (hidden == 0.0).any()


def test_same_seed_same_plan(planner: Planner) -> None:
    a, b = planner.plan(box_scene(), top_k=3), planner.plan(box_scene(), top_k=3)
    assert [g.to_json() for g in a.grasps] == [g.to_json() for g in b.grasps]


def test_informed_orientations_beat_uniform_sampling() -> None:
    found = {}
    for mode in ("uniform", "informed"):
        result = Planner(small(mode), scorer=FittedScorer(), point_classifier=None).plan(
            box_scene()
        )
        found[mode] = result.counts["collision_free"]
    assert found["informed"] > 3 * max(found["uniform"], 1)


def test_out_of_reach_object_is_an_empty_result_with_the_reason(planner: Planner) -> None:
    far = box_scene(x=1.5)
    far = replace(far, points=far.points[far.points[:, 0] > 1.2])  # the box and its table
    result = planner.plan(far)
    assert not result.grasps and "reach" in result.reason


def test_table_alone_has_nothing_to_grasp(planner: Planner) -> None:
    result = planner.plan(SceneInput(points=table()))
    assert not result.grasps and "nothing above the table" in result.reason


def test_nan_points_are_dropped_and_counted(planner: Planner) -> None:
    scene = box_scene()
    pts = scene.points.copy()
    pts[::50] = np.nan
    result = planner.plan(replace(scene, points=pts), top_k=2)
    assert result.counts["dropped_nonfinite"] == len(pts[::50]) and result.grasps


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((0, 3)), "empty"),
        (np.full((100, 3), np.nan), "finite"),
        (box_scene().points * 1000.0, "millimetres"),
        (box_scene().points[:, [1, 2, 0]] + np.array([0.0, 0.0, 1.0]), "camera"),  # z = depth
        (box_scene().points + np.array([4.0, 0.0, 0.0]), "not the robot's scene"),
    ],
)
def test_bad_clouds_are_refused_clearly(planner: Planner, points: np.ndarray, match: str) -> None:
    with pytest.raises(SceneInputError, match=match):
        planner.plan(SceneInput(points=points))


K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
# 0.9 m above the box looking straight down (+z of the camera along -z of base).
T_CAM = np.array(
    [[0.0, -1.0, 0.0, 0.6], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.8], [0, 0, 0, 1]]
)


def camera_view(points: np.ndarray, rng: np.random.Generator) -> CameraView:
    """A depth map (z-buffer of the cloud) and an image in which the object is bright."""
    cam = (points - T_CAM[:3, 3]) @ T_CAM[:3, :3]
    uv = np.round((cam @ K.T)[:, :2] / cam[:, 2:]).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < 160) & (uv[:, 1] >= 0) & (uv[:, 1] < 120)
    depth = np.full((120, 160), np.inf, np.float32)
    np.minimum.at(depth, (uv[ok, 1], uv[ok, 0]), cam[ok, 2].astype(np.float32))
    depth[~np.isfinite(depth)] = 0.0
    image = rng.integers(50, 80, depth.shape).astype(np.uint8)
    image[(depth > 0) & (depth < 0.85)] = 210  # nearer than the table: the box top
    return CameraView(name="tof", K=K, T_base_cam=T_CAM, image=image, depth=depth)


def test_image_grasp_points_come_first(planner: Planner) -> None:
    rng = np.random.default_rng(0)
    scene = box_scene()
    view = camera_view(scene.points, rng)
    X, y = image_points.training_examples([view], lambda p: bool(p[2] > TABLE_Z + 0.05), 600, rng)
    with_images = Planner(
        planner.settings, scorer=planner.scorer, point_classifier=image_points.fit(X, y)
    )
    result = with_images.plan(replace(scene, views=(view,)), top_k=3)
    assert 0 < result.counts["points_from_images"] <= result.counts["points"]
    assert result.grasps
    other = replace(scene, views=(replace(view, name="stereo"),))  # not the trained camera
    assert with_images.plan(other, top_k=1).counts["points_from_images"] == 0


class _Constant:
    """A pinch scorer that rates every pinch alike."""

    def __init__(self, p: float) -> None:
        self.p = p

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        return np.full(len(features), self.p)


def test_pinches_are_offered_when_asked_checked_and_ranked_by_their_own_scorer() -> None:
    s = small()
    scene = SceneInput(points=np.r_[table(), rod((0.6, 0.0), (1.0, 0.3))], viewpoints=VIEW)
    likely = Planner(s, scorer=FittedScorer(), point_classifier=None, pinch_scorer=_Constant(1.0))
    held_only = likely.plan(scene, "r", top_k=200)
    assert held_only.to_json().get("version") is None
    assert held_only.grasps and all(g.descent == 0.0 for g in held_only.grasps)

    result = likely.plan(scene, "r", top_k=200, pinches=True)
    pinches = [g for g in result.grasps if g.descent > 0.0]
    assert result.counts["pinch_candidates"] > 0 and pinches
    first = next(k for k, g in enumerate(result.grasps) if g.descent > 0.0)
    assert all(g.score == 1.0 for g in result.grasps[:first])  # scored 1.0, only ties go first
    assert result.to_json()["version"] == 2
    # checked against the rod standing on the exact table, its lower sides included
    rod_points = scene.points[scene.points[:, 2] > TABLE_Z + 0.001]
    hand = HandCollisionChecker(rod_points, np.array([[0.0, 0.0, 1.0, TABLE_Z]]))
    for g in pinches:
        assert (g.spread, g.preshape, g.score) == (0.0, s.pinch.preshape, 1.0)
        assert g.joints is not None  # arm IK solved, as for any grasp
        T = model.fk_palm(model.arm_model(), np.asarray(g.joints)).homogeneous
        np.testing.assert_allclose(T[:3, 3], g.palm_pose.position, atol=1e-6)
        assert not hand.collides(T, g.spread, g.preshape)
        assert hand.approach_clear(T, g.spread, g.preshape)

    unlikely = Planner(s, scorer=FittedScorer(), point_classifier=None, pinch_scorer=_Constant(0.0))
    ranked = unlikely.plan(scene, "r", top_k=200, pinches=True).grasps
    assert ranked[0].descent == 0.0 and ranked[-1].descent > 0.0
