"""`eval --full-system`: judging finished jobs (buckets, times, summary, table) from job records.

The records below carry the executive's and the planner's own reason strings; the grasps
themselves are not run here (one takes minutes), only the judging and the wiring to the demo loop.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from typing import Any

import numpy as np
import pytest

from stair_grasp.api.demo import DemoRun
from stair_grasp.common.bus import BusConfig
from stair_grasp.lab import cli, full_system
from stair_grasp.lab.evaluation import EVAL_SEED_BASE, PAPER, wilson
from stair_grasp.lab.full_system import (
    FullSystemSettings,
    failure_bucket,
    format_report,
    outcome,
    post_to_motion,
    rejection_kind,
    summarise,
)
from stair_grasp.schemas import ObjectPoses, ObjectState, Pose, keys
from stair_grasp.simulator.objects import NOVEL_CLASSES

T0 = 1_800_000_000.0
LIFTED = 0.19  # m: the simulator saw the object up
SUCCESS_TIMINGS = {
    "perceive": 0.6,
    "plan": 0.9,
    "move": 20.0,
    "grasp": 4.0,
    "lift": 6.0,
    "verify": 2.0,
}


def job(
    status: str = "succeeded",
    stage: str = "done",
    reason: str = "",
    timings: dict[str, float] | None = None,
    rejections: list[str] | None = None,
    queued: float = 0.3,
    attempts: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """A finished job as GET /grasp/<id> returns it."""
    timings = dict(SUCCESS_TIMINGS if timings is None else timings)
    return {
        "id": f"job-{status}-{stage}",
        "status": status,
        "stage": stage,
        "reason": reason,
        "request": {"after": "hold", "planner": "prm", "scene": "latest", "attempts": 3},
        "frame_id": "base",
        "grasp": None,
        "timings": timings,
        "rejections": rejections or [],
        "attempts": attempts or [],
        "created": T0,
        "updated": T0 + queued + sum(timings.values()),
    }


PLAN = {"perceive": 0.5, "plan": 2.0}
IK = "grasp 0: no IK for the grasp pose"
PRE_IK = "grasp 1: no IK for pre-grasp (4 cm back along the approach)"
COLLIDES = "grasp 2: the approach collides with the scene"
NO_PATH = "grasp 3: PRM found no path in 1.0 s"

CANCELED = job("canceled", "move", "canceled by request; the arm holds")
MISSED = job("aborted", "grasp", "the fingers closed on nothing (F1, F2, F3 at 140°, 141°, 139°); "
             "the arm holds")  # fmt: skip
REJECTED = job("aborted", "plan", "no reachable grasp among 3: no grasp could be planned",
               PLAN, [IK, COLLIDES, PRE_IK])  # fmt: skip

CASES = [
    (job(), False, ""),
    (job(), True, "timeout"),
    (CANCELED, True, "timeout"),
    (CANCELED, False, "cancelled"),
    (job("aborted", "perceive", "perception published no scene within 10 s", {}), False,
     "perception"),
    (job("aborted", "perceive", "no perception on the bus during perceive: start it", {}), False,
     "perception"),
    (job("aborted", "plan", "no arm_driver on the bus during plan: start it", PLAN), False, "arm"),
    (job("aborted", "plan", "the planner found no grasp: nothing above the table: the cloud "
         "holds only the table plane", PLAN), False, "perception"),
    (job("aborted", "plan", "the planner found no grasp: every candidate collides or is blocked "
         "(3 by palm in cloud)", PLAN), False, "no candidate"),
    (job("aborted", "plan", "the planner found no grasp: no candidate has an arm IK solution "
         "within the joint limits: the object is out of reach", PLAN), False, "no IK"),
    (job("aborted", "plan", f"no reachable grasp among 2: no grasp could be planned (first: {IK})",
         PLAN, [IK, PRE_IK]), False, "no IK"),
    (REJECTED, False, "no path"),
    (job("aborted", "plan", "no reachable grasp among 1: no grasp could be planned",
         PLAN, [NO_PATH]), False, "no path"),
    (job("aborted", "plan", "the planner found no grasp: the cloud is empty: nothing to grasp",
         PLAN), False, "perception"),
    (job("aborted", "plan", "grasp planning: no answer within 30 s", PLAN), False, "other"),
    (job("aborted", "plan", "the arm is fault (faults: J2 velocity), not holding: it cannot "
         "start a grasp", PLAN), False, "other"),
    (job("aborted", "move", "the arm driver aborted the pre_grasp: torque limit on J2",
         {**PLAN, "move": 3.0}), False, "arm"),
    (MISSED, False, "missed"),
    (job("aborted", "verify", "the object slipped out during the lift: the fingers closed on "
         "nothing (F1, F2, F3 at 140°, 140°, 140°); the arm holds"), False, "slipped"),
    (job("aborted", "verify", "the object still stands on the table after the lift (80 of 90 "
         "points remain): the hand may hold only part of it or something else"), False,
     "slipped"),
    (job("aborted", "verify", "the arm feels no weight in the lifted hand (-3 g, at least 15 g "
         "needed): the fingers stalled on something other than the object"), False, "missed"),
    (job("aborted", "verify", "cannot verify the lift: only 3 cloud points near the grasp "
         "before lifting"), False, "perception"),
    (job("aborted", "verify", "internal error in the executive: boom"), False, "other"),
]  # fmt: skip


@pytest.mark.parametrize(("record", "timed_out", "bucket"), CASES)
def test_each_failure_lands_in_its_bucket(record: dict, timed_out: bool, bucket: str) -> None:
    assert failure_bucket(record, timed_out) == bucket
    assert bucket == "" or bucket in full_system.BUCKETS


def test_rejections_are_told_apart() -> None:
    assert [rejection_kind(r) for r in (IK, PRE_IK, COLLIDES, NO_PATH)] == [
        "no IK",
        "no IK",
        "collision",
        "no path",
    ]
    assert rejection_kind("grasp 4: its joints are outside the joint limits") == "no IK"


def test_post_to_motion_is_the_queue_perceive_and_plan_and_only_once_the_arm_moved() -> None:
    assert post_to_motion(job(queued=0.3)) == pytest.approx(0.3 + 0.6 + 0.9)
    assert post_to_motion(job("aborted", "plan", "x", PLAN)) is None
    judged = outcome(DemoRun(seed=7, objects=["mug_0"], job=job(queued=0.3)), "single", [LIFTED])
    assert judged.post_to_end == pytest.approx(0.3 + sum(SUCCESS_TIMINGS.values()))
    assert (judged.bucket, judged.objects, judged.kind) == ("", ("mug_0",), "single")


def test_a_retried_job_times_its_first_motion_by_its_first_try() -> None:
    first = {"perceive": 0.2, "plan": 0.4, "move": 3.0, "grasp": 1.0, "recover": 4.0}
    both = {k: SUCCESS_TIMINGS.get(k, 0.0) + first.get(k, 0.0) for k in {*first, *SUCCESS_TIMINGS}}
    missed = {"rank": 1, "stage": "grasp", "reason": "closed on nothing", "timings": first}
    retried = job(timings=both, queued=0.3, attempts=[missed])
    assert post_to_motion(retried) == pytest.approx(0.3 + 0.2 + 0.4)
    judged = outcome(DemoRun(seed=7, objects=["mug_0"], job=retried), "single", [LIFTED])
    assert judged.tries == 2 and judged.bucket == ""


def test_a_retry_that_finds_nothing_left_counts_as_the_miss_before_it() -> None:
    missed = {"rank": 1, "stage": "grasp", "reason": "the hand closed on nothing", "timings": {}}
    reason = "the planner found no grasp: nothing above the table: the cloud holds only the table"
    gone = job("aborted", "plan", reason, PLAN, attempts=[missed])
    assert failure_bucket(gone) == "missed"
    assert failure_bucket(job("aborted", "plan", reason, PLAN)) == "perception"


def runs() -> list[tuple[DemoRun, str]]:
    return [
        (DemoRun(seed=50_000, objects=["mug_0"], job=job(queued=0.2)), "single"),
        (DemoRun(seed=50_001, objects=["can_0"], job=MISSED), "single"),
        (DemoRun(seed=50_002, objects=["box_0"], job=job(queued=1.0)), "single"),
        (DemoRun(seed=50_003, objects=["cup_0", "duck_1"], job=REJECTED), "clutter"),
        (DemoRun(seed=50_004, objects=["ring_0"], job=CANCELED, timed_out=True), "clutter"),
    ]


def test_the_summary_counts_successes_with_wilson_intervals_beside_the_paper() -> None:
    summary = summarise([outcome(run, kind, [LIFTED]) for run, kind in runs()])
    single, clutter = summary["single"], summary["clutter"]
    assert (single["grasps"], single["successes"], clutter["successes"]) == (3, 2, 0)
    assert single["ci95"] == list(wilson(2, 3)) and clutter["ci95"] == list(wilson(0, 2))
    assert single["paper"] == PAPER["single"] and clutter["target"] == 0.80
    assert single["failures"] == {"missed": 1}
    assert clutter["failures"] == {"no path": 1, "timeout": 1}
    assert clutter["rejections"] == {"no IK": 2, "collision": 1}
    assert single["post_to_motion"]["n"] == 3 and clutter["post_to_motion"]["n"] == 1
    assert single["post_to_motion"]["median"] == pytest.approx(0.3 + 0.6 + 0.9)  # the middle one
    assert single["stage_median"]["plan"] == pytest.approx(0.9)
    assert single["first_try"] == {"successes": 2, "rate": 2 / 3} and single["tries"] == 3


def test_the_table_shows_rates_times_buckets_and_each_grasp() -> None:
    outcomes = [outcome(run, kind, [LIFTED]) for run, kind in runs()]
    result = {
        "summary": summarise(outcomes),
        "settings": {"classes": ["mug", "can"], "after": "hold", "attempts": 3},
        "seconds": 600.0,
        "grasps": [asdict(o) for o in outcomes],
    }
    text = format_report(result)
    assert "66.7% [" in text and "STAIR (paper) 76%" in text and "GPD (dense clutter) 93%" in text
    assert "missed" in text and "no path" in text and "timeout" in text
    assert "closed on nothing" in text and "cup_0, duck_1" in text
    assert len(text.splitlines()) >= 5 + len(outcomes)


@pytest.mark.parametrize("rises", [[], [0.01], [0.18, 0.01]])
def test_a_success_the_simulator_did_not_see_is_unconfirmed(rises: list[float]) -> None:
    judged = outcome(DemoRun(seed=7, objects=["mug_0"], job=job()), "single", rises)
    assert judged.bucket == "unconfirmed"
    assert summarise([judged])["single"]["successes"] == 0
    row = format_report(
        {"summary": summarise([judged]), "settings": {"classes": ["mug"], "after": "hold",
         "attempts": 3}, "seconds": 60.0, "grasps": [asdict(judged)]}
    )  # fmt: skip
    assert "the simulator did not see" in row


class _Simulator:
    """The simulator's ground truth, replaced: every object rises `lift` m by a verify."""

    def __init__(self, lift: float) -> None:
        self.lift, self.z = lift, 0.0

    def request(self, topic: str, msg: Any, reply_type: type, timeout: float) -> ObjectPoses:
        assert topic == keys.SIM_GROUND_TRUTH
        pose = Pose(position=np.array([0.6, 0.0, self.z]), quaternion=np.array([0, 0, 0, 1.0]))
        state = ObjectState(name="mug_0", object_class="mug", pose=pose, size=np.full(3, 0.1))
        return ObjectPoses(stamp=T0, table_height=-0.1, objects=[state])

    def progress(self, truth: full_system.GroundTruth, seed: int) -> None:
        """A job's life as the demo loop reports it: posted, then verifying with the object up."""
        truth.see(seed, job("accepted", "-"))
        self.z = self.lift
        truth.see(seed, job("executing", "verify"))
        self.z = 0.0


@pytest.mark.parametrize(("lift", "rate"), [(0.18, 1.0), (0.0, 0.0)])
def test_scenes_come_from_the_evaluation_range_with_novel_classes(monkeypatch, lift, rate):
    calls: list[dict[str, Any]] = []
    simulator = _Simulator(lift)
    truth = full_system.GroundTruth(simulator)  # type: ignore[arg-type]

    def demo_loop(bus_config, url, token, **kw):  # the scene loop, replaced: no system runs
        calls.append(kw)
        done = []
        for s in range(kw["seed"], kw["seed"] + kw["scenes"]):
            simulator.progress(truth, s)
            done.append(DemoRun(seed=s, objects=["mug_0"], job=job()))
            kw["on_run"](done[-1])
        return done

    monkeypatch.setattr(full_system, "run_demo", demo_loop)
    seen = []
    settings = FullSystemSettings(single=2, clutter=1, seed=3)
    result = full_system.run_full_system(settings, BusConfig(), "http://x", "t", seen.append, truth)
    base = EVAL_SEED_BASE + 3000
    assert [(c["kind"], c["seed"], c["scenes"]) for c in calls] == [
        ("single", base, 2),
        ("clutter", base + 2, 1),
    ]
    assert all(c["classes"] == NOVEL_CLASSES and c["record_timeouts"] for c in calls)
    assert all(c["on_progress"] == truth.see for c in calls)
    assert [g["seed"] for g in result["grasps"]] == [base, base + 1, base + 2]
    assert [list(g["rises"]) for g in result["grasps"]] == [[pytest.approx(lift)]] * 3
    assert len(seen) == 3 and result["summary"]["clutter"]["rate"] == rate


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--classes", "mug,plate"], "training classes ['plate']"),
        (["--classes", "teapot"], "unknown object classes ['teapot']"),
        (["--single", "0", "--clutter", "0"], "no grasps"),
        (["--job-timeout", "0"], "job timeout"),
        (["--attempts", "0"], "attempts must be 1 to 5"),
    ],
)
def test_bad_settings_fail_clearly_before_any_system_starts(argv, message, capsys, tmp_path):
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["eval", "--full-system", "--data-dir", str(tmp_path), *argv])
    assert args.func(args) == cli.EXIT_FAILED
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # no `up` was started in the data dir
