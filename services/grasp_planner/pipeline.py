"""The grasp planner's orchestrator: the paper's Table 1 as separately timed, numbered stages.

    1. points        grasp points: the 2-D image classifier through the registered depth,
                     topped up (or, with no usable images, replaced) by cloud samples
    2. orientations  hand orientations per point (uniform over SO(3) and/or informed), and the
                     palm poses they give, slid onto the centroid of the object around their
                     point, each with a sampled spread and preshape, backed off until the
                     closing fingers clear the table, less those whose palm would sweep into
                     the scene (a cheap test whose every rejection stage 4 would make too);
                     asked for pinches, also the pinch candidates of low objects (pinch.py)
    3. ik            arm inverse kinematics (skipped hand-only)
    4. fingers       a finger configuration with which neither hand nor arm collides and whose
                     approach is clear
    5. features      the paper's 19 features of each remaining candidate's local cloud, those
                     of the hand's pose and what lies between its fingers, and of the whole
                     object it holds; held grasps whose open hand lies more than max_hidden
                     where no camera saw empty space are dropped first (the cloud cannot clear
                     them)
    6. score         the grasp classifier's probability of success (of a pinch: the pinch
                     classifier's)
    7. rank          best first (`ranking`: the held grasps of standing objects before those
                     of objects lying flat; in each, the classifier's few best, the object
                     deepest in the hand first, pinches by score among them), the top k

Each stage is delegated; `plan` returns a GraspList with per-stage timings and counts, and when
it is empty, the reason.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from threadpoolctl import ThreadpoolController

from stair_grasp.common.voxels import voxel_means
from stair_grasp.grasp_planner import (
    candidates,
    cloud_views,
    image_points,
    occlusion,
    orientations,
    pinch,
)
from stair_grasp.grasp_planner.errors import ModelError
from stair_grasp.grasp_planner.features import FEATURE_NAMES, compute_features
from stair_grasp.grasp_planner.ranking import ranked
from stair_grasp.grasp_planner.scene_input import SceneInput, checked
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.schemas import Grasp, GraspList, Pose

log = logging.getLogger(__name__)

STAGES = ("points", "orientations", "ik", "fingers", "features", "score", "rank")
#: The feature columns ranking orders by: the object's depth in the hand among the best-scored,
#: and the top of what lies between the fingers (a standing object's above pinch.max_top).
_DEPTH = FEATURE_NAMES.index("grasp_depth")
_TOP = FEATURE_NAMES.index("grasp_top")


class Scorer(Protocol):
    """The grasp classifier: `predict_proba(features (M, len(FEATURE_NAMES))) -> (M,)` in [0, 1]."""

    def predict_proba(self, features: np.ndarray) -> np.ndarray: ...


class _Clock:
    """Times the stages into `timings` (seconds)."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = time.perf_counter() - start


class Planner:
    """Plans ranked grasps on scenes with one settings object and its models (loaded once).

    scorer defaults to the packaged grasp classifier, point_classifier to the packaged 2-D
    grasp-point model (without it, and for scenes without images, grasp points are sampled from
    the cloud), pinch_scorer to the packaged pinch classifier (loaded when first asked for).
    """

    def __init__(
        self,
        settings: PlannerSettings | None = None,
        *,
        scorer: Scorer | None = None,
        point_classifier: image_points.PointClassifier | None = None,
        pinch_scorer: Scorer | None = None,
    ) -> None:
        self.settings = settings or PlannerSettings()
        self._pinch_scorer = pinch_scorer
        self._threads = ThreadpoolController()
        if scorer is None:
            from stair_grasp.grasp_planner.classifier import GraspClassifier

            scorer = GraspClassifier.load(self.settings.grasp_model or None)
        self.scorer = scorer
        self.point_classifier = point_classifier
        if point_classifier is None and self.settings.points.use_images:
            try:
                self.point_classifier = image_points.PointClassifier.load(
                    self.settings.point_model or None
                )
            except ModelError as exc:
                log.warning("no 2-D grasp-point model (%s): grasp points come from the cloud", exc)

    @property
    def pinch_scorer(self) -> Scorer:
        """The pinch classifier (ModelError if its file is missing, refused or not a pinch's)."""
        if self._pinch_scorer is None:
            from stair_grasp.grasp_planner.classifier import GraspClassifier

            path = self.settings.pinch_model or None
            self._pinch_scorer = GraspClassifier.load(path, primitive="pinch")
        return self._pinch_scorer

    def plan(
        self,
        scene: SceneInput,
        request_id: str = "",
        hand_only: bool = False,
        top_k: int = 0,
        pinches: bool = False,
    ) -> GraspList:
        """Ranked grasps on the scene (raises SceneInputError on input no plan can come from);
        pinches: pinch candidates too, and the list's grasp JSON is version 2.

        BLAS and OpenMP run on one thread meanwhile: a plan's matrices are small, and BLAS's idle
        threads spin, doubling the plan's CPU time (bench/planner.py) for no gain in wall time.
        The classifier's OpenMP threads, beside a busy simulator and arm driver, took the
        scoring stage to 165–550 ms in 7 of 19 plans of a whole-system run (median 26 ms).
        """
        with self._threads.limit(limits=1):
            return self._plan(scene, request_id, hand_only, top_k, pinches)

    def _plan(
        self, scene: SceneInput, request_id: str, hand_only: bool, top_k: int, pinches: bool
    ) -> GraspList:
        s = self.settings
        top_k = top_k or s.top_k
        scene = checked(scene, s.scene_checks)
        rng = np.random.default_rng(s.seed)
        clock = _Clock()
        counts: dict[str, int] = {"cloud": len(scene.points)}
        if scene.dropped_nonfinite:
            counts["dropped_nonfinite"] = scene.dropped_nonfinite

        def result(grasps: list[Grasp], reason: str = "") -> GraspList:
            clock.timings["total"] = sum(clock.timings.values())
            if reason:
                log.info("plan %s: no grasp: %s", request_id, reason)
            return GraspList(
                request_id=request_id,
                stamp=time.time(),
                grasps=grasps,
                reason=reason,
                timings=dict(clock.timings),
                counts=counts,
                json_version=2 if pinches else 1,
            )

        # 1. grasp points
        with clock.stage("points"):
            plane = scene.table_plane
            if plane is None:
                plane = candidates.estimate_table_plane(scene.points, rng)
            points, from_images = self._points(scene, plane, rng)
        counts["points"], counts["points_from_images"] = len(points), from_images
        if len(points) == 0:
            return result([], _no_points_reason(scene.points, plane, s))

        # 2. orientations -> palm poses
        with clock.stage("orientations"):
            if len(scene.viewpoints) == 0:  # a bare cloud: where its cameras most likely stood
                eye = cloud_views.estimated_viewpoint(scene.points)
                scene = replace(scene, viewpoints=eye[None])
            above = candidates.above_plane(scene.points, plane, s.fingers.tolerance)
            voxels, _ = voxel_means(scene.points[above], s.orientations.object_gap / 2)
            voxel_tree = _tree(voxels.reshape(-1, 3))  # the cloud above the table, thinned
            # The normals come from the objects' own surfaces, not from the table beside them.
            objects = _tree(scene.points[above]) if above.any() else None
            rot = orientations.sample(
                points, _tree(scene.points) if objects is None else objects, s.orientations, rng,
                scene.viewpoints, voxel_tree if voxel_tree.n else None,
            )  # fmt: skip
            poses, index = candidates.palm_poses(points, rot, s.orientations.standoff, rng)
            if len(poses) > s.max_candidates:
                pick = np.sort(rng.choice(len(poses), s.max_candidates, replace=False))
                poses, index = poses[pick], index[pick]
            counts["candidates"] = len(poses)
            if s.orientations.centre_radius > 0.0:
                labels = candidates.object_labels(voxel_tree, s.orientations.object_gap)
                centres = candidates.object_centres(
                    points, voxel_tree, labels, s.orientations.centre_radius
                )
                poses = candidates.centre_on_objects(poses, centres[index])
            spread = rng.choice(np.asarray(s.fingers.spreads, float), size=len(poses))
            preshape = rng.choice(np.asarray(s.fingers.preshapes, float), size=len(poses))
            poses, clear = candidates.clear_of_table(poses, spread, preshape, points[index], plane)
            blocked = ~clear
            blocked[clear] = candidates.palm_sweep_blocked(
                poses[clear], objects, plane, s.fingers.tolerance
            )
            poses, spread, preshape = poses[~blocked], spread[~blocked], preshape[~blocked]
            descent = np.zeros(len(poses))
            if pinches and plane is not None:
                gap = s.orientations.object_gap
                pinch_poses = pinch.pinch_poses(voxel_tree.data, plane, gap, s.pinch)
                counts["pinch_candidates"] = len(pinch_poses)
                poses = np.concatenate([poses, pinch_poses])
                spread = np.r_[spread, np.zeros(len(pinch_poses))]
                preshape = np.r_[preshape, np.full(len(pinch_poses), s.pinch.preshape)]
                descent = np.r_[descent, np.full(len(pinch_poses), s.pinch.descent)]
        counts["rejected_table"] = int((~clear).sum())
        counts["rejected_palm_sweep"] = int(blocked.sum()) - counts["rejected_table"]

        # 3. arm IK
        q: np.ndarray | None = None
        with clock.stage("ik"):
            if not hand_only:
                q, found = candidates.solve_ik(poses, s.ik)
                poses, q, spread, preshape = poses[found], q[found], spread[found], preshape[found]
                descent = descent[found]
        counts["ik"] = len(poses)
        if len(poses) == 0:
            if int(blocked.sum()) == counts["candidates"]:
                return result([], "every candidate's hand would press into the cloud or table")
            return result([], _out_of_reach_reason(points))

        # 4. finger configuration, collision and approach
        with clock.stage("fingers"):
            choice = _fingers(scene.points, plane, s, poses, spread, preshape, q, descent > 0.0)
            keep = choice.ok
            poses, spread, preshape = poses[keep], choice.spread[keep], choice.preshape[keep]
            q, descent = None if q is None else q[keep], descent[keep]
        counts["collision_free"] = len(poses)
        counts.update({f"rejected_{k}": v for k, v in choice.rejected.items()})
        if len(poses) == 0:
            return result([], _collision_reason(choice.rejected))

        # 5. features
        with clock.stage("features"):
            views = occlusion.depth_views(scene.views) or cloud_views.rendered_views(
                scene.points, scene.viewpoints
            )
            hidden = occlusion.hand_hidden(poses, spread, preshape, views)
            # A pinch's fingertips slide in under the object's sides, which no camera sees.
            seen = (hidden <= s.max_hidden) | (descent > 0.0)
            poses, spread, preshape = poses[seen], spread[seen], preshape[seen]
            q, descent, hidden = None if q is None else q[seen], descent[seen], hidden[seen]
            features = compute_features(scene.points, poses, spread, preshape, plane, views, hidden)
        counts["rejected_hidden"] = int((~seen).sum())
        if len(poses) == 0:
            return result([], "every collision-free hand lies where no camera saw empty space")

        # 6. score
        with clock.stage("score"):
            pinched = descent > 0.0
            scores = np.zeros(len(features))
            scores[~pinched] = self.scorer.predict_proba(features[~pinched])
            if pinched.any():
                scores[pinched] = self.pinch_scorer.predict_proba(features[pinched])
            scores = np.clip(scores, 0.0, 1.0)

        # 7. rank
        with clock.stage("rank"):
            standing = features[:, _TOP] > s.pinch.max_top if s.standing_first else None
            order = ranked(scores, features[:, _DEPTH], top_k, s.deep_first, pinched, standing)
            quats = Rotation.from_matrix(poses[order, :3, :3]).as_quat().reshape(-1, 4)
            grasps = [
                _grasp(
                    r + 1,
                    scores[i],
                    poses[i],
                    quat,
                    spread[i],
                    preshape[i],
                    None if q is None else q[i],
                    dict(zip(FEATURE_NAMES, features[i].tolist(), strict=True)),
                    descent[i],
                )
                for r, (i, quat) in enumerate(zip(order, quats, strict=True))
            ]
        counts["grasps"] = len(grasps)
        return result(grasps)

    def _points(
        self, scene: SceneInput, plane: np.ndarray | None, rng: np.random.Generator
    ) -> tuple[np.ndarray, int]:
        """Stage 1: the image classifier's best points (on the cameras it was trained for, at
        most `image_share` of `count`), topped up with points sampled from the cloud to `count`;
        returns them and how many came from images.
        """
        p = self.settings.points
        views = [
            v
            for v in scene.views
            if v.name in p.image_cameras and v.image is not None and v.depth is not None
        ]
        from_images = np.zeros((0, 3))
        if p.use_images and self.point_classifier is not None and views:
            best = replace(p, count=max(1, round(p.count * p.image_share)))
            from_images, _ = image_points.image_points(
                views, self.point_classifier, best, lambda q: candidates.graspable(q, plane, p)
            )
        missing = p.count - len(from_images)
        if missing <= 0:
            return from_images, len(from_images)
        sampled = candidates.cloud_points(scene.points, plane, replace(p, count=missing), rng)
        return np.concatenate([from_images, sampled]), len(from_images)


def _fingers(
    points: np.ndarray,
    plane: np.ndarray | None,
    s: PlannerSettings,
    poses: np.ndarray,
    spread: np.ndarray,
    preshape: np.ndarray,
    q: np.ndarray | None,
    pinched: np.ndarray,
) -> candidates.FingerChoice:
    """Stage 4 for held grasps and pinches: a pinch keeps its preshape and its hand is checked
    against the objects standing on the table without the noise its fingertips slide through
    (`pinch.standing_cloud`); its arm, far above that noise, as a held grasp's. Pinches come
    only with a table plane."""
    held = candidates.FingerSelector(points, plane, s.fingers, with_arm=q is not None)
    if plane is None or not pinched.any():
        return held.choose(poses, spread, preshape, q)
    fixed = replace(s.fingers, preshapes=(s.pinch.preshape,))
    near = pinch.near_pinches(points, poses[pinched], s.pinch)
    standing = pinch.standing_cloud(points[near], plane, s.pinch.floor, s.fingers.tolerance)
    pinches = candidates.FingerSelector(standing, plane, fixed, q is not None, arm_of=held)
    out_spread, out_preshape = spread.copy(), preshape.copy()
    ok, rejected = np.zeros(len(poses), bool), dict.fromkeys(candidates.REJECTIONS, 0)
    for mask, selector in ((~pinched, held), (pinched, pinches)):
        part = selector.choose(
            poses[mask], spread[mask], preshape[mask], None if q is None else q[mask]
        )
        out_spread[mask], out_preshape[mask], ok[mask] = part.spread, part.preshape, part.ok
        rejected = {k: n + part.rejected[k] for k, n in rejected.items()}
    return candidates.FingerChoice(out_spread, out_preshape, ok, rejected)


def _tree(points: np.ndarray) -> cKDTree:
    """A k-d tree for one plan's few queries: unbalanced, it builds in about half the time of a
    balanced one (4.6 against 8.8 ms on 30k points) and answers them as fast."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def _grasp(
    rank: int,
    score: float,
    pose: np.ndarray,
    quat: np.ndarray,
    spread: float,
    preshape: float,
    joints: np.ndarray | None,
    features: dict[str, float],
    descent: float,
) -> Grasp:
    """One ranked Grasp; quat (x, y, z, w) is the pose's rotation (converted for all at once)."""
    return Grasp(
        rank=rank,
        score=float(score),
        palm_pose=Pose(position=np.asarray(pose[:3, 3], float), quaternion=np.asarray(quat)),
        spread=float(spread),
        preshape=float(preshape),
        joints=None if joints is None else np.asarray(joints, float),
        features=features,
        descent=float(descent),
    )


def _no_points_reason(points: np.ndarray, plane: np.ndarray | None, s: PlannerSettings) -> str:
    above = candidates.above_plane(points, plane, s.points.table_clearance)
    if not above.any():
        return "nothing above the table: the cloud holds only the table plane"
    nearest = float(np.linalg.norm(points[above], axis=1).min())
    return (
        f"no grasp point within the arm's reach: the nearest point above the table is "
        f"{nearest:.2f} m from the shoulder (reach {s.points.max_reach:.2f} m)"
    )


def _out_of_reach_reason(points: np.ndarray) -> str:
    nearest = float(np.linalg.norm(points, axis=1).min())
    return (
        f"no candidate has an arm IK solution within the joint limits: the object is out of "
        f"reach (nearest grasp point {nearest:.2f} m from the shoulder)"
    )


def _collision_reason(rejected: dict[str, int]) -> str:
    parts = ", ".join(f"{n} by {k.replace('_', ' ')}" for k, n in rejected.items() if n)
    return f"every candidate collides or is blocked ({parts})"
