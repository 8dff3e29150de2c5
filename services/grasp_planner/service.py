"""The grasp planner on the bus: keeps the latest perceived scene, answers plan requests.

- subscribes `perception/scene` (only the newest is kept), and plans once on the first, for
  no one, so that the first request does not pay for the libraries' first calls;
- serves `planner/plan`: PlanRequest -> GraspList, on `request.scene` when it carries one, else
  on the latest scene; bad input or a missing scene is an empty GraspList with the reason;
- liveliness "grasp_planner" and health at 1 Hz (scenes received, plans, empty plans, errors);
- `planner/motion` (MotionRequest -> MotionPlan in the latest scene): motion_service's.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.process import configure_service_logging, stop_event_on_signals
from stair_grasp.grasp_planner.errors import PlannerError
from stair_grasp.grasp_planner.motion_service import register_motion
from stair_grasp.grasp_planner.pipeline import Planner
from stair_grasp.grasp_planner.scene_input import from_scene
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.schemas import GraspList, PlanRequest, Scene, keys

log = logging.getLogger(__name__)

SERVICE = "grasp_planner"


class PlannerService:
    """Connects a Planner to the bus; `run(stop)` serves until `stop` is set."""

    def __init__(
        self,
        settings: PlannerSettings,
        bus_config: BusConfig | None = None,
        planner: Planner | None = None,
    ) -> None:
        self.settings = settings
        self._lock = threading.Lock()
        self._latest: Scene | None = None
        self.planner: Planner | None = planner
        self._planner_error = ""
        self._plan_lock = threading.Lock()  # one plan at a time: the warm-up's, then requests'
        #: Set once the warm-up plan on the first scene has ended (see `_warm_up`).
        self.warmed_up = threading.Event()
        if planner is None:  # models load before the service announces itself
            try:
                self.planner = Planner(settings)
            except PlannerError as exc:
                self._planner_error = f"the planner cannot start: {exc}"
                log.error("%s", self._planner_error)
        self.bus = Bus(SERVICE, bus_config)
        health = self.bus.health
        health.set_missing("scene", "no scene from perception yet")
        health.state = "error" if self._planner_error else "ok"
        health.detail = self._planner_error
        self.bus.subscribe(keys.PERCEPTION_SCENE, Scene, self._on_scene, latest=True)
        self.bus.serve(keys.PLANNER_PLAN, PlanRequest, self.handle_plan)
        register_motion(self.bus, self.latest_scene)
        self.bus.publish_health()

    def latest_scene(self) -> Scene | None:
        """The newest scene perception published (None before the first)."""
        with self._lock:
            return self._latest

    def _on_scene(self, scene: Scene) -> None:
        with self._lock:
            first, self._latest = self._latest is None, scene
        self.bus.health.count("scenes")
        self.bus.health.clear_missing("scene")
        if first and self.planner is not None:
            threading.Thread(target=self._warm_up, args=(scene,), name="warm-up").start()

    def _warm_up(self, scene: Scene) -> None:
        """Plan once on the first scene, for no one: a process's first plan pays for the
        libraries' first calls (a few hundred ms on a laptop), which a user's first grasp
        should not."""
        assert self.planner is not None
        t0 = time.perf_counter()
        try:
            with self._plan_lock:
                self.planner.plan(from_scene(scene, "warm-up"), "warm-up")
            log.info("warmed up on the first scene in %.0f ms", (time.perf_counter() - t0) * 1e3)
        except Exception as exc:  # the scene's own fault: requests report theirs
            log.info("the warm-up plan on the first scene failed: %s", exc)
        finally:
            self.warmed_up.set()

    def handle_plan(self, request: PlanRequest) -> GraspList:
        """Plan on the request's scene or the latest; never raises (the reason says what failed)."""
        health = self.bus.health
        health.count("plans")

        def empty(reason: str) -> GraspList:
            health.count("plans_empty")
            log.info("plan %s: %s", request.request_id, reason)
            return GraspList(request_id=request.request_id, stamp=time.time(), reason=reason)

        if self.planner is None:
            return empty(self._planner_error)
        scene = request.scene if request.scene is not None else self.latest_scene()
        if scene is None:
            return empty("no scene: perception has published none and the request carries none")
        source = "request" if request.scene is not None else f"perception/scene #{scene.seq}"
        try:
            with self._plan_lock:
                result = self.planner.plan(
                    from_scene(scene, source),
                    request.request_id,
                    request.hand_only,
                    request.top_k,
                    request.pinch,
                )
        except PlannerError as exc:
            health.count("plans_bad_input")
            return empty(str(exc))
        except Exception as exc:  # a planner bug must not take the service down
            health.count("plans_failed")
            log.exception("plan %s failed", request.request_id)
            return empty(f"internal planner error: {type(exc).__name__}: {exc}")
        if not result.grasps:
            health.count("plans_empty")
        stages = ", ".join(f"{k} {v * 1e3:.0f}" for k, v in result.timings.items() if k != "total")
        log.info(
            "plan %s: %d grasps of %d candidates in %.0f ms (%s)",
            request.request_id,
            len(result.grasps),
            result.counts.get("candidates", 0),
            result.timings.get("total", 0.0) * 1e3,
            stages,
        )
        return result

    def run(self, stop: threading.Event) -> None:
        log.info("grasp planner serving %s", self.bus.key(keys.PLANNER_PLAN))
        stop.wait()

    def close(self) -> None:
        self.bus.close()


def main(argv: list[str] | None = None) -> int:
    """`python -m stair_grasp.grasp_planner`: serve until SIGINT/SIGTERM."""
    parser = argparse.ArgumentParser(prog="python -m stair_grasp.grasp_planner")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    configure_service_logging(args.log_level)
    try:
        settings = PlannerSettings.load()
    except PlannerError as exc:
        log.error("%s", exc)
        return 2
    stop = stop_event_on_signals()
    service = PlannerService(settings)
    try:
        service.run(stop)
    finally:
        service.close()
    return 0
