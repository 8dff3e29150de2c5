"""`stair-grasp demo`: grasp objects in fresh simulated scenes, one job each, and print a table.

Against a running `stair-grasp up` (the sim profile): for each scene it asks the simulator for
a new layout (`sim/reset`), waits for the arm to hold at home again (the reset puts it there at
once, which the driver's safety checks see as a fault until they clear; should the arm sag
meanwhile, the reset is asked again) and for perception to see the layout, submits POST /grasp
and follows the job to its end, telling `on_progress` each change of its status, stage or try.
With `pictures`, each grasp a job chooses is drawn into the newest scene's camera image
(`picture`) as `seed-<seed>.png` there, a later try's grasp over an earlier one's. Nothing is
judged here beyond what the executive reports.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from stair_grasp.api.executive import grasp_from_json
from stair_grasp.api.picture import save_grasp_picture
from stair_grasp.api.store import TERMINAL
from stair_grasp.api.waiting import POLL, Latest
from stair_grasp.common.bus import Bus, BusConfig, BusError
from stair_grasp.common.robot import params
from stair_grasp.schemas import ArmState, Scene, SimReset, SimStatus, keys

log = logging.getLogger(__name__)

SETTLE = 1.5  # s for perception to publish a scene of the new layout
ARM_HOLD_TIMEOUT = 10.0  # s for the arm to hold after a reset
ARM_STEADY = 1.0  # s the arm must hold, without a break, before a job starts
HOME_TOLERANCE = 0.05  # rad: a joint this far from home after a reset has the reset asked again
RESET_TRIES = 3
CANCEL_GRACE = 60.0  # s a timed-out job is given to end canceled when timeouts are recorded


@dataclass(frozen=True)
class DemoRun:
    """One scene's job as it ended; `timed_out`: canceled here after the job timeout;
    `picture`: the PNG of its last chosen grasp, if one was written."""

    seed: int
    objects: list[str]
    job: dict[str, Any]
    timed_out: bool = False
    picture: Path | None = None


def run_demo(
    bus_config: BusConfig,
    url: str,
    token: str,
    *,
    scenes: int,
    seed: int,
    kind: str,
    after: str,
    attempts: int | None = None,
    job_timeout: float = 180.0,
    settle: float = SETTLE,
    arm_timeout: float = ARM_HOLD_TIMEOUT,
    classes: Sequence[str] = (),
    on_run: Callable[[DemoRun], None] | None = None,
    record_timeouts: bool = False,
    on_progress: Callable[[int, dict[str, Any]], None] | None = None,
    pictures: Path | None = None,
) -> list[DemoRun]:
    """Lay out `scenes` scenes from `seed` on (of `classes`, () the simulator's all), grasp in
    each (`attempts` tries per job; None: the API's default); the finished jobs, each also given
    to `on_run` as it ends. `on_progress(seed, job)` hears each change of a job's status, stage or
    try; with `pictures` (a directory), each chosen grasp is drawn there. A job over
    `job_timeout` is canceled, then raises TimeoutError, or with `record_timeouts` is waited for
    and recorded."""
    runs = []
    headers = {"Authorization": f"Bearer {token}"}
    with Bus("demo", bus_config) as bus, httpx.Client(base_url=url, headers=headers) as http:
        arm: Latest[ArmState] = Latest()
        bus.subscribe(keys.ARM_STATE, ArmState, arm.put, latest=True)
        scenes_seen: Latest[Scene] = Latest()
        if pictures is not None:
            bus.subscribe(keys.PERCEPTION_SCENE, Scene, scenes_seen.put, latest=True)
        for s in range(seed, seed + scenes):
            status = _reset(
                bus, arm, SimReset(kind=kind, seed=s, classes=list(classes)), arm_timeout
            )
            time.sleep(settle)
            body: dict[str, Any] = {"after": after}
            if attempts is not None:
                body["attempts"] = attempts
            r = http.post("/grasp", json=body)
            r.raise_for_status()
            watch = _Watch(s, scenes_seen, pictures, on_progress)
            job, timed_out = _follow(http, r, job_timeout, record_timeouts, watch.see)
            runs.append(DemoRun(s, status.objects, job, timed_out, watch.picture))
            if on_run is not None:
                on_run(runs[-1])
    return runs


def _follow(
    http: httpx.Client,
    posted: httpx.Response,
    timeout: float,
    record_timeouts: bool,
    see: Callable[[dict[str, Any]], None],
) -> tuple[dict[str, Any], bool]:
    """Poll the job POST /grasp answered with, each state shown to `see`, until it ends; the last
    state and whether it was canceled here after `timeout` (see run_demo)."""
    location, deadline = posted.headers["location"], time.monotonic() + timeout
    job, timed_out = posted.json(), False
    while True:
        see(job)
        if job["status"] in TERMINAL:
            return job, timed_out
        if time.monotonic() > deadline and not timed_out:
            http.post(f"{location}/cancel")
            if not record_timeouts:
                raise TimeoutError(f"job {job['id']} did not finish in {timeout:.0f} s")
            timed_out, deadline = True, time.monotonic() + CANCEL_GRACE
        elif time.monotonic() > deadline:
            raise TimeoutError(f"job {job['id']} still runs after its cancel")
        time.sleep(0.2)
        job = http.get(location).json()


@dataclass
class _Watch:
    """What the demo has told of one scene's job: its last status, stage and try, and the last
    grasp drawn (with `pictures`, into the newest scene, as `seed-<seed>.png`)."""

    seed: int
    scenes: Latest[Scene]
    pictures: Path | None
    on_progress: Callable[[int, dict[str, Any]], None] | None
    shown: tuple[Any, ...] = ()
    drawn: dict[str, Any] | None = None
    picture: Path | None = None

    def see(self, job: dict[str, Any]) -> None:
        now = (job["status"], job["stage"], len(job.get("attempts") or ()))
        if self.on_progress is not None and now != self.shown:
            self.on_progress(self.seed, job)
        self.shown = now
        grasp = job.get("grasp")
        if self.pictures is not None and grasp is not None and grasp != self.drawn:
            self.drawn = grasp
            written = self._draw(self.pictures / f"seed-{self.seed}.png", grasp)
            self.picture = written or self.picture

    def _draw(self, path: Path, grasp: dict[str, Any]) -> Path | None:
        """None (and a warning) when there is no image or the file cannot be written: a picture
        never stops the demo."""
        scene = self.scenes.after(0)
        label = f"seed {self.seed}: grasp {grasp['rank']}, score {grasp['score']:.2f}"
        try:
            if scene is not None and save_grasp_picture(
                path, scene.cameras, grasp_from_json(grasp), label
            ):
                return path
            log.warning("no camera image to draw seed %d's grasp on", self.seed)
        except (OSError, ValueError) as exc:
            log.warning("no picture of seed %d's grasp: %s", self.seed, exc)
        return None


def _reset(bus: Bus, arm: Latest[ArmState], reset: SimReset, arm_timeout: float) -> SimStatus:
    """Lay out the scene and wait for the arm to hold at home, asking again (RESET_TRIES in all)
    when it holds elsewhere."""
    for _ in range(RESET_TRIES):
        status = bus.request(keys.SIM_RESET, reset, SimStatus, 60.0)
        if not status.ok:
            raise BusError(f"the simulator refused scene {reset.seed}: {status.reason}")
        state = wait_for_hold(arm, time.monotonic(), arm_timeout)
        off = np.abs(np.asarray(state.positions) - params.WAM_HOME)
        if off.max() <= HOME_TOLERANCE:
            return status
    raise BusError(
        f"the arm holds {off.max():.2f} rad from home (joint {int(off.argmax()) + 1}) after "
        f"{RESET_TRIES} resets of scene {reset.seed}"
    )


def wait_for_hold(
    arm: Latest[ArmState], since: float, timeout: float, steady: float = ARM_STEADY
) -> ArmState:
    """The arm's state once it has held for `steady` s without a break, counted from states
    arrived after monotonic `since` (a fault's jump or sag ends in a hold elsewhere, which the
    caller judges); TimeoutError (with the last mode seen) after `timeout` s."""
    deadline = time.monotonic() + timeout
    held_since: float | None = None
    while True:
        state = arm.newer_than(since)
        now = time.monotonic()
        if state is not None and state.mode == "hold":
            held_since = now if held_since is None else held_since
            if now - held_since >= steady:
                return state
        else:
            held_since = None
        if now > deadline:
            mode = "no state" if state is None else f"mode {state.mode} {state.faults}"
            raise TimeoutError(f"the arm does not hold {timeout:.0f} s after the reset ({mode})")
        time.sleep(POLL)


def table(runs: list[DemoRun]) -> str:
    """The runs as lines a person reads, then the success count."""
    lines = [f"{'seed':>5}  {'objects':<24} {'status':<10} tries {'stage':<8} seconds  reason"]
    for run in runs:
        job = run.job
        seconds = sum(job["timings"].values())
        tries = 1 + len(job.get("attempts") or ())
        lines.append(
            f"{run.seed:>5}  {', '.join(run.objects)[:24]:<24} {job['status']:<10} {tries:>5} "
            f"{job['stage'] or '-':<8} {seconds:7.1f}  {job['reason']}"
        )
    ok = sum(run.job["status"] == "succeeded" for run in runs)
    lines.append(f"{ok} of {len(runs)} grasps succeeded")
    return "\n".join(lines)
