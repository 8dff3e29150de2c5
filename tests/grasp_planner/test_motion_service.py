"""The planner/motion queryable: handler replies in every case; served over a real Zenoh router."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.robot import params
from stair_grasp.grasp_planner.motion import MotionPlanner
from stair_grasp.grasp_planner.motion_service import motion_handler, register_motion, scene_key
from stair_grasp.schemas import Grasp, MotionPlan, MotionRequest, Pose, Scene, keys

TABLE = np.array([0.0, 0.0, 1.0, 0.10])


def scene(seq: int = 1) -> Scene:
    rng = np.random.default_rng(seq)
    obj = np.array([0.6, 0.0, -0.05]) + rng.uniform(-0.03, 0.03, (1500, 3)) * [1, 1, 5 / 3]
    table = np.c_[rng.uniform(0.3, 1.0, 2000), rng.uniform(-0.5, 0.5, 2000), np.full(2000, -0.1)]
    points = np.concatenate([obj, table]).astype(np.float32)
    return Scene(stamp=100.0 + seq, seq=seq, points=points, table_plane=TABLE)


def grasp(rank: int = 1, height: float = 0.06) -> Grasp:
    pose = Pose(position=np.array([0.6, 0.0, height]), quaternion=np.array([1.0, 0.0, 0.0, 0.0]))
    return Grasp(rank=rank, score=0.8, palm_pose=pose, spread=0.0, preshape=0.6)


def request(*grasps: Grasp) -> MotionRequest:
    return MotionRequest(request_id="job-1", grasps=list(grasps), start=params.WAM_READY)


def test_without_a_scene_the_reply_says_so() -> None:
    counts: Counter[str] = Counter()
    handle = motion_handler(MotionPlanner(), lambda: None, lambda name: counts.update([name]))
    plan = handle(request(grasp()))
    assert plan.request_id == "job-1" and plan.grasp is None
    assert plan.reason == "no scene perceived yet" and counts["motion/no_scene"] == 1


def test_plans_in_the_latest_scene_and_keeps_its_roadmap() -> None:
    latest = [scene(1)]
    counts: Counter[str] = Counter()
    planner = MotionPlanner()
    handle = motion_handler(planner, lambda: latest[0], lambda name: counts.update([name]))
    first = handle(request(grasp(rank=1, height=-0.03), grasp(rank=2)))
    assert first.grasp is not None and first.grasp.rank == 2
    assert len(first.rejections) == 1 and first.rejections[0].startswith("grasp 1: ")
    handle(request(grasp()))
    assert planner.queries[1].milestones > planner.queries[0].milestones
    assert planner.scene_key == scene_key(latest[0]) == (101.0, 1)
    latest[0] = scene(2)  # a new scene: new roadmaps
    handle(request(grasp()))
    assert planner.scene_key == (102.0, 2) and len(planner.queries) == 3
    assert counts["motion/planned"] == 3


def test_a_scene_in_another_frame_is_refused() -> None:
    s = scene(1)
    wrong = Scene(stamp=s.stamp, seq=s.seq, frame_id="tof", points=s.points)
    plan = motion_handler(MotionPlanner(), lambda: wrong)(request(grasp()))
    assert plan.grasp is None and "frame 'tof'" in plan.reason


def test_an_unexpected_error_still_gets_a_reply() -> None:
    def broken() -> Scene:
        raise RuntimeError("perception cache is gone")

    counts: Counter[str] = Counter()
    plan = motion_handler(MotionPlanner(), broken, lambda name: counts.update([name]))(
        request(grasp())
    )
    assert "perception cache is gone" in plan.reason and counts["motion/errors"] == 1


@pytest.mark.integration
def test_served_on_the_bus(bus_config: BusConfig) -> None:
    with Bus("grasp_planner", bus_config) as server, Bus("api", bus_config) as client:
        register_motion(server, lambda: scene(1))
        assert not client.wait_for({"grasp_planner"}, timeout=5.0)
        plan = client.request(keys.PLANNER_MOTION, request(grasp()), MotionPlan, timeout=10.0)
        assert plan.request_id == "job-1" and plan.grasp is not None
        assert [s.name for s in plan.segments][:3] == ["pre_grasp", "approach", "lift"]
        assert server.health.counts()["motion/planned"] == 1
