"""The planner service over a real Zenoh router: latest scene, request scenes, bad input, health."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
from planner_fakes import FittedScorer

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy.router import router_in_thread
from stair_grasp.grasp_planner.pipeline import Planner
from stair_grasp.grasp_planner.service import SERVICE, PlannerService
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.schemas import GraspList, Health, PlanRequest, Scene, keys

pytestmark = pytest.mark.integration
TABLE_Z = -0.10


def box_scene(seq: int, x: float = 0.6, scale: float = 1.0) -> Scene:
    gx, gy = np.meshgrid(np.arange(0.3, 1.0, 0.008), np.arange(-0.4, 0.4, 0.008))
    table = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, TABLE_Z)]
    g = np.arange(-0.03, 0.0301, 0.005)
    top = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + np.array([x, 0.0])
    box = np.c_[top, np.full(len(top), TABLE_Z + 0.1)]
    points = (np.r_[table, box] * scale).astype(np.float32)
    return Scene(stamp=float(seq), seq=seq, points=points)


@pytest.fixture(scope="module")
def bus_config() -> Iterator[BusConfig]:
    with router_in_thread() as config:
        yield config


def small_planner() -> tuple[PlannerSettings, Planner]:
    s = PlannerSettings()
    s = replace(
        s,
        points=replace(s.points, count=10),
        orientations=replace(s.orientations, per_point=10),
    )
    return s, Planner(s, scorer=FittedScorer(), point_classifier=None)


@pytest.fixture(scope="module")
def service(bus_config: BusConfig) -> Iterator[PlannerService]:
    settings, planner = small_planner()
    svc = PlannerService(settings, bus_config, planner=planner)
    yield svc
    svc.close()


@pytest.fixture(scope="module")
def client(bus_config: BusConfig, service: PlannerService) -> Iterator[Bus]:
    bus = Bus("api", bus_config)
    assert bus.wait_for({SERVICE}, timeout=10.0) == set()
    yield bus
    bus.close()


def plan(client: Bus, **kw) -> GraspList:
    return client.request(keys.PLANNER_PLAN, PlanRequest(**kw), GraspList, timeout=30.0)


def test_before_any_scene_the_reply_says_so(client: Bus) -> None:
    reply = plan(client, request_id="early")
    assert reply.request_id == "early" and not reply.grasps
    assert "no scene" in reply.reason


def test_plans_on_the_latest_scene_and_on_the_request_scene(
    client: Bus, service: PlannerService
) -> None:
    pub = client.publisher(keys.PERCEPTION_SCENE, Scene, large=True)
    deadline = time.monotonic() + 10.0
    while service.latest_scene() is None and time.monotonic() < deadline:
        pub.put(box_scene(seq=3))
        time.sleep(0.1)
    assert service.latest_scene() is not None and service.latest_scene().seq == 3
    reply = plan(client, request_id="a", top_k=2)
    assert reply.reason == "" and 1 <= len(reply.grasps) <= 2
    assert reply.grasps[0].joints is not None and reply.timings["total"] > 0
    hand = plan(client, request_id="b", top_k=1, hand_only=True)
    assert hand.grasps and hand.grasps[0].joints is None
    far = plan(client, request_id="c", scene=box_scene(seq=9, x=1.6))
    assert not far.grasps and "reach" in far.reason


def test_the_first_scene_warms_the_planner_up_once_for_no_one(
    bus_config: BusConfig, client: Bus
) -> None:
    settings, planner = small_planner()
    planned: list[str] = []
    plan_for = planner.plan

    def counted(scene, request_id="", *rest):  # type: ignore[no-untyped-def]
        planned.append(request_id)
        return plan_for(scene, request_id, *rest)

    planner.plan = counted  # type: ignore[method-assign]
    other = PlannerService(settings, bus_config, planner=planner)
    try:
        pub = client.publisher(keys.PERCEPTION_SCENE, Scene, large=True)
        for seq in range(3):
            pub.put(box_scene(seq=10 + seq))
            time.sleep(0.1)
        assert other.warmed_up.wait(10.0)
        time.sleep(0.3)
        assert planned == ["warm-up"]
        assert other.bus.health.counts().get("plans", 0) == 0
    finally:
        other.close()


def test_bad_request_scenes_get_a_reason_not_a_crash(client: Bus) -> None:
    mm = plan(client, request_id="mm", scene=box_scene(seq=4, scale=1000.0))
    assert not mm.grasps and "millimetres" in mm.reason
    empty = Scene(stamp=1.0, seq=5, points=np.zeros((0, 3), np.float32))
    assert "empty" in plan(client, request_id="e", scene=empty).reason
    # and the service still answers afterwards
    assert plan(client, request_id="again", top_k=1).grasps


def test_health_counts_plans(client: Bus, bus_config: BusConfig) -> None:
    seen: list[Health] = []
    client.subscribe(keys.health(SERVICE), Health, seen.append)
    deadline = time.monotonic() + 5.0
    while not seen and time.monotonic() < deadline:
        time.sleep(0.1)
    assert seen and seen[-1].service == SERVICE and seen[-1].state in ("ok", "degraded")
    assert seen[-1].counters.get("plans", 0) >= 1
