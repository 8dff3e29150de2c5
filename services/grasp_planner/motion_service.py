"""The planner's `planner/motion` queryable: MotionRequest -> MotionPlan in the latest scene.

`register_motion(bus, latest_scene_getter)` is called by the planner's service; the getter
returns the newest perceived `schemas.Scene` (or None before the first one). The scene's
(stamp, seq) names it: PRM roadmaps are kept while it stays the same. The cloud is cleared of
the robot's own points at the first request's start joints (the arm is taken not to have moved
since perception saw it). Every request gets a reply: a plan, or an empty plan whose `reason`
says what went wrong.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from stair_grasp.common.bus import Bus
from stair_grasp.grasp_planner.errors import PlannerError
from stair_grasp.grasp_planner.motion import MotionPlanner, MotionSettings
from stair_grasp.grasp_planner.scene_input import from_scene
from stair_grasp.schemas import MotionPlan, MotionRequest, Scene, keys

log = logging.getLogger(__name__)


def scene_key(scene: Scene) -> tuple[float, int]:
    """What names one scene for the roadmaps' sake."""
    return (float(scene.stamp), int(scene.seq))


def motion_handler(
    planner: MotionPlanner,
    latest_scene_getter: Callable[[], Scene | None],
    count: Callable[[str], None] = lambda _name: None,
) -> Callable[[MotionRequest], MotionPlan]:
    """The request handler: plans in the latest scene; `count` receives outcome counter names."""

    def handle(request: MotionRequest) -> MotionPlan:
        try:
            scene = latest_scene_getter()
            if scene is None:
                count("motion/no_scene")
                return MotionPlan(request_id=request.request_id, reason="no scene perceived yet")
            cloud = from_scene(scene)
            # The arm is taken to be where it was when the cloud was seen: at the start.
            planner.set_scene(
                cloud.points, cloud.table_plane, scene_key(scene), arm_joints=request.start
            )
            plan = planner.plan(request)
        except PlannerError as exc:
            count("motion/failed")
            return MotionPlan(request_id=request.request_id, reason=str(exc))
        except Exception as exc:  # a reply is owed whatever happened; the log keeps the trace
            log.exception("motion request %s failed", request.request_id)
            count("motion/errors")
            return MotionPlan(
                request_id=request.request_id, reason=f"motion planning failed: {exc}"
            )
        count("motion/planned" if plan.grasp is not None else "motion/failed")
        log.info(
            "motion %s: %s in %.2f s (%d rejected)",
            request.request_id,
            f"grasp {plan.grasp.rank}" if plan.grasp is not None else plan.reason,
            plan.planning_time,
            len(plan.rejections),
        )
        return plan

    return handle


def register_motion(
    bus: Bus,
    latest_scene_getter: Callable[[], Scene | None],
    settings: MotionSettings | None = None,
) -> MotionPlanner:
    """Serve `planner/motion` on the bus; returns the planner (its `queries` hold query times)."""
    planner = MotionPlanner(settings)
    bus.serve(
        keys.PLANNER_MOTION,
        MotionRequest,
        motion_handler(planner, latest_scene_getter, bus.health.count),
    )
    return planner
