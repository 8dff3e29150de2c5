"""The executive against perception, planner and driver doubles on a real Zenoh bus.

One rig serves the whole module; services taken off the bus: test_api_executive_faults.py.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from api_fakes import CLOSED, REACHING, SETTINGS, STEP, Rig, running_rig
from helpers import wait_until

from stair_grasp.api.arm_link import BLOCKED
from stair_grasp.arm_driver.control import NOT_REACHED

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    with running_rig(tmp_path_factory.mktemp("exec")) as rig:
        yield rig


@pytest.fixture
def rig(shared: Rig) -> Rig:
    shared.cell.reset()
    time.sleep(0.1)  # a scene of the cell before the reset, still in flight, arrives first
    return shared


def _steps(rig: Rig, job_id: str) -> list[str]:
    return [c.removeprefix(f"{job_id}-") for c in rig.cell.commands]


def test_a_job_runs_every_stage_then_places_the_object(rig: Rig) -> None:
    rig.cell.segment_time = {"approach": 0.4}
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    assert job.stage == "done" and job.reason == ""
    assert _steps(rig, job_id) == [
        "pre_grasp",
        "hand-preshape",
        "approach",
        "hand-close",
        "lift",
        "place",
        "hand-open",
        "retreat",
        "hand-restore",
        "return",
    ]
    assert len(set(rig.cell.commands)) == len(rig.cell.commands)  # nothing sent twice
    # the transit is planned with the hand as it was; it preshapes at the pre-grasp and gets
    # its start shape back (the most closed finger for all) before the transit home
    np.testing.assert_allclose(rig.cell.start_hand, [0.0, 0.2])
    assert [(what, spread) for what, spread, _ in rig.cell.hand_moves] == [
        ("preshape", 0.0),
        ("restore", 0.0),
    ]
    np.testing.assert_allclose(rig.cell.hand_moves[0][2], [0.6] * 3)
    np.testing.assert_allclose(rig.cell.hand_moves[1][2], [0.2] * 3)
    assert set(job.timings) == {"perceive", "plan", "move", "grasp", "lift", "verify", "place"}
    assert job.grasp is not None and job.grasp["rank"] == 1
    assert job.rejections == ["grasp 2: collides with the table"]
    # the heartbeat runs at >= 10 Hz while the arm moves
    beats = [b for b in rig.cell.beats if b > rig.cell.beats[0] + 0.05]
    assert len(beats) >= 10 * (beats[-1] - beats[0]) * 0.9
    assert wait_until(lambda: rig.published and rig.published[-1].status == "succeeded", 2)
    mine = [m for m in rig.published if m.id == job_id]
    assert {m.stage for m in mine} >= {"perceive", "lift", "done"}
    # every change, in order (the announcer thread keeps the executive's order)
    assert mine[0].status == "accepted" and mine[-1].status == "succeeded"
    assert [m.stamp for m in mine] == sorted(m.stamp for m in mine)


def test_a_pinch_closes_the_hand_while_the_palm_descends_and_backs_off_through_the_ascent(
    rig: Rig,
) -> None:
    rig.cell.descent, rig.cell.close_time = 0.025, 0.3
    rig.cell.segment_time = {"descent": 0.3}
    job = rig.finish(rig.submit())
    assert job.status == "succeeded", job.reason
    assert rig.cell.pinches_asked is True
    steps = _steps(rig, job.id)
    assert steps[:3] == ["pre_grasp", "hand-preshape", "approach"]
    assert set(steps[3:5]) == {"hand-close", "descent"}  # both sent at once
    assert steps[5:] == ["lift", "place", "hand-open", "ascent", "retreat", "hand-restore",
                         "return"]  # fmt: skip
    arrived = rig.cell.arrivals
    assert abs(arrived["hand-close"] - arrived["descent"]) < 0.2  # neither waited for the other
    assert arrived["lift"] > arrived["descent"] + 0.3  # the lift after both
    assert job.grasp is not None and job.grasp["descent"] == 0.025  # version 2's grasp


def test_hold_keeps_the_object_after_the_lift(rig: Rig) -> None:
    job_id = rig.submit(after="hold")
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    assert _steps(rig, job_id) == ["pre_grasp", "hand-preshape", "approach", "hand-close", "lift"]
    assert "place" not in job.timings


def test_cancel_stops_the_arm_mid_approach(rig: Rig) -> None:
    rig.cell.segment_time = {"approach": 5.0}
    job_id = rig.submit()
    assert wait_until(lambda: f"{job_id}-approach" in rig.cell.commands, 5)
    canceling = rig.executive.cancel(job_id)
    assert canceling.status == "canceling"
    job = rig.finish(job_id, timeout=3.0)
    assert job.status == "canceled" and job.stage == "move"
    assert [c.id for c in rig.cell.cancels] == [f"{job_id}-approach"]
    assert _steps(rig, job_id)[-1] == "approach"  # nothing after the cancel


def test_an_unreachable_object_aborts_with_the_planners_reasons(rig: Rig) -> None:
    rig.cell.unreachable = True
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and job.stage == "plan"
    assert job.reason == (
        "no reachable grasp among 1: no IK for any grasp (first: grasp 2: collides with the table)"
    )
    assert job.rejections == ["grasp 2: collides with the table"]
    assert rig.cell.commands == []


def test_no_grasp_aborts_with_the_planners_reason(rig: Rig) -> None:
    rig.cell.no_grasps = True
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and "no candidates" in job.reason


def test_a_lost_can_link_aborts_and_nothing_runs_after(rig: Rig) -> None:
    rig.cell.abort_segment = "approach"
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "move"
    assert "lost CAN link" in job.reason
    assert _steps(rig, job_id) == ["pre_grasp", "hand-preshape", "approach"]


def test_fingers_closing_on_nothing_abort_before_the_lift(rig: Rig) -> None:
    rig.cell.closed_fingers = (CLOSED, CLOSED, CLOSED)
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "grasp"
    assert "closed on nothing" in job.reason
    assert "lift" not in _steps(rig, job_id)


def test_a_missed_grasp_is_backed_off_from_and_the_next_one_tried(rig: Rig) -> None:
    rig.cell.empty_closes = 1
    rig.cell.grasps_per_plan = 2
    job_id = rig.submit(attempts=2)
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    first = ["pre_grasp", "hand-preshape", "approach", "hand-close"]
    back = ["hand-open", "retreat", "hand-restore", "return"]
    again = [f"try2-{step}" for step in [*first, "lift", "place", *back]]
    assert _steps(rig, job_id) == [*first, *back, *again]
    assert len(set(rig.cell.commands)) == len(rig.cell.commands)  # nothing sent twice
    [missed] = job.attempts
    assert missed["rank"] == 1 and missed["stage"] == "grasp"
    assert "closed on nothing" in missed["reason"]
    assert set(missed["timings"]) == {"perceive", "plan", "move", "grasp"}
    assert job.grasp is not None and job.grasp["rank"] == 2  # the tried grasp was dropped
    drop = "grasp 2: collides with the table"
    assert job.rejections == [drop, f"try 2: {drop}"]
    assert job.timings["recover"] > 0.0
    assert job.timings["move"] > missed["timings"]["move"]  # both tries' moves add up


@pytest.mark.parametrize(
    ("other_load", "reason"),
    [(0.0, "the arm feels no weight in the lifted hand"), (0.3, "still stands on the table")],
)
def test_a_grasp_that_slips_is_set_down_before_the_next_try(
    rig: Rig, other_load: float, reason: str
) -> None:
    rig.cell.object_lifts = False
    rig.cell.other_load = other_load  # the fingers hold nothing, or something else
    rig.cell.grasps_per_plan = 2
    job_id = rig.submit(after="hold", attempts=2)
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "verify"
    assert reason in job.reason
    steps = _steps(rig, job_id)
    lifted = ["pre_grasp", "hand-preshape", "approach", "hand-close", "lift"]
    back = ["place", "hand-open", "retreat", "hand-restore", "return"]
    again = [f"try2-{step}" for step in lifted]
    assert steps == [*lifted, *back, *again]  # the last try's miss is not backed off from
    assert [a["stage"] for a in job.attempts] == ["verify"]


def _push_wrist_on_set_down(rig: Rig) -> np.ndarray:
    """The place leaves the fake arm with J6 0.5 rad off: the positions."""
    pushed = REACHING + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0])
    rig.cell.ends_at["place"] = pushed
    return pushed


def test_a_segment_that_cannot_start_from_the_arm_is_not_sent(rig: Rig) -> None:
    rig.cell.ends_at["pre_grasp"] = REACHING + np.array([0.5, 0, 0, 0, 0, 0, 0])
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and job.stage == "move"
    assert "0.480 rad from the approach's start at joint 1" in job.reason
    assert _steps(rig, job.id) == ["pre_grasp", "hand-preshape"]


def test_a_set_down_that_pushes_the_arm_off_the_plan_is_tried_again_from_there(
    rig: Rig,
) -> None:
    """The set-down of a slipped grasp pushes the wrist 0.5 rad off the plan: the back-off along
    the plan would be refused, so none is sent and the next try plans from where the arm is."""
    rig.cell.object_lifts = False
    rig.cell.grasps_per_plan = 2
    pushed = _push_wrist_on_set_down(rig)
    job_id = rig.submit(after="hold", attempts=2)
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "verify"  # the object never comes up
    lifted = ["pre_grasp", "hand-preshape", "approach", "hand-close", "lift"]
    again = [f"try2-{step}" for step in lifted]
    assert _steps(rig, job_id) == [*lifted, "place", "hand-open", *again]
    np.testing.assert_allclose(rig.cell.start, pushed)  # try 2 planned from the pushed arm
    assert [a["stage"] for a in job.attempts] == ["verify"]


def test_a_place_that_pushes_the_arm_off_the_plan_ends_with_the_object_set_down(
    rig: Rig,
) -> None:
    _push_wrist_on_set_down(rig)
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and job.stage == "place"
    assert "object is set down and the hand open" in job.reason
    assert "0.500 rad from the retreat's start at joint 6" in job.reason
    assert _steps(rig, job.id)[-2:] == ["place", "hand-open"]  # no retreat sent


def test_cancel_while_recovering_stops_the_arm_and_tries_no_more(rig: Rig) -> None:
    rig.cell.empty_closes = 1
    rig.cell.grasps_per_plan = 2
    rig.cell.segment_time = {"retreat": 5.0}
    job_id = rig.submit(attempts=3)
    assert wait_until(lambda: f"{job_id}-retreat" in rig.cell.commands, 5)
    rig.executive.cancel(job_id)
    job = rig.finish(job_id, timeout=3.0)
    assert job.status == "canceled" and job.stage == "recover"
    assert [c.id for c in rig.cell.cancels] == [f"{job_id}-retreat"]
    assert _steps(rig, job_id)[-1] == "retreat"  # no further try
    assert [a["stage"] for a in job.attempts] == ["grasp"]  # why it was recovering


def test_no_new_try_takes_the_grasp_that_missed(rig: Rig) -> None:
    rig.cell.empty_closes = 1
    job = rig.finish(rig.submit(attempts=3))
    assert job.status == "aborted" and job.stage == "plan"
    assert job.reason == "every grasp the planner found is one tried already (1 missed)"
    assert len(job.attempts) == 1


def test_an_object_left_on_the_table_fails_verify(rig: Rig) -> None:
    rig.cell.object_lifts = False
    rig.cell.other_load = 0.3  # the hand lifted something, not the object
    job_id = rig.submit()
    job = rig.finish(job_id)
    assert job.status == "aborted" and job.stage == "verify"
    assert "still stands on the table" in job.reason
    assert "place" not in _steps(rig, job_id)


@pytest.mark.parametrize(("object_mass", "status"), [(0.03, "succeeded"), (0.0, "aborted")])
def test_a_lift_the_cloud_cannot_judge_is_judged_by_its_weight(
    rig: Rig, object_mass: float, status: str
) -> None:
    rig.cell.object_points = 5  # a thin object the cameras barely see among its neighbours
    rig.cell.object_mass = object_mass
    job = rig.finish(rig.submit(after="hold", attempts=1))
    assert job.status == status
    if status == "aborted":
        assert job.stage == "verify" and "the arm feels no weight" in job.reason


def test_a_job_canceled_while_queued_never_runs(rig: Rig) -> None:
    rig.cell.segment_time = {"approach": 0.5}
    first = rig.submit()
    second = rig.submit()
    assert rig.executive.cancel(second).status == "canceled"
    assert rig.finish(first).status == "succeeded"
    time.sleep(0.2)
    assert not any(c.startswith(second) for c in rig.cell.commands)


def test_a_briefly_faulted_arm_is_waited_for(rig: Rig) -> None:
    rig.cell.mode, rig.cell.mode_until = "fault", time.monotonic() + 0.5  # just after a reset
    job = rig.finish(rig.submit(after="hold"))
    assert job.status == "succeeded", job.reason


def test_an_arm_that_stays_faulted_aborts_the_job(rig: Rig) -> None:
    rig.cell.mode, rig.cell.mode_until = "fault", time.monotonic() + 30.0
    t0 = time.monotonic()
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and job.stage == "plan"
    assert job.reason.startswith("the arm is fault")
    assert 1.0 <= time.monotonic() - t0 < 5.0  # arm_ready_timeout
    assert rig.cell.commands == []


def test_segments_start_where_the_arm_is_when_it_is_near(rig: Rig) -> None:
    # Each fake segment moves 0.02 rad on from the previous one; the pre-grasp and the approach
    # leave the arm at REACHING, 0.02 and then 0.04 rad short of their ends.
    rig.cell.ends_at.update(pre_grasp=REACHING, approach=REACHING)
    job = rig.finish(rig.submit(after="hold"))
    assert job.status == "succeeded", job.reason
    sent = rig.cell.trajectories
    np.testing.assert_allclose(sent["approach"][0], REACHING)  # 0.02 off: started from the arm
    np.testing.assert_allclose(sent["approach"][-1], REACHING + 2 * STEP)
    # 0.04 off at the lift, beyond the tolerance: the offset is faded out over the lift
    np.testing.assert_allclose(sent["lift"][0], REACHING)
    np.testing.assert_allclose(sent["lift"][-1], REACHING + 3 * STEP)


def test_a_lift_starts_once_the_pushed_arm_has_come_to_rest(rig: Rig) -> None:
    """The closing fingers push the wrist: the arm still moves when they stall and comes to rest
    0.3 s later, 0.01 rad on. The lift starts there, not where the arm was passing through."""
    rest = rig.cell.positions + 0.01
    rig.cell.velocities = np.full(7, 0.3)

    def come_to_rest() -> None:
        while not any(c.endswith("hand-close") for c in rig.cell.commands):
            time.sleep(0.01)
        time.sleep(0.3)
        rig.cell.positions, rig.cell.velocities = rest, np.zeros(7)

    threading.Thread(target=come_to_rest, daemon=True).start()
    job = rig.finish(rig.submit(after="hold"))
    assert job.status == "succeeded", job.reason
    np.testing.assert_allclose(rig.cell.trajectories["lift"][0], rest)


def test_an_object_set_down_early_ends_the_place_not_the_job(rig: Rig) -> None:
    rig.cell.abort_segment = "place"
    rig.cell.abort_reason = f"{NOT_REACHED}: 0.036 rad off after settling"
    job = rig.finish(rig.submit())
    assert job.status == "succeeded", job.reason
    assert _steps(rig, job.id)[-4:] == ["hand-open", "retreat", "hand-restore", "return"]


def test_a_back_off_held_short_of_its_goal_goes_on_to_the_return(rig: Rig) -> None:
    rig.cell.abort_segment = "retreat"  # the open hand brushes the object on the way out
    rig.cell.abort_reason = f"{NOT_REACHED}: 0.025 rad off after settling"
    job = rig.finish(rig.submit())
    assert job.status == "succeeded", job.reason
    assert _steps(rig, job.id)[-3:] == ["retreat", "hand-restore", "return"]


def test_an_approach_blocked_short_of_the_grasp_closes_where_it_stopped(rig: Rig) -> None:
    rig.cell.abort_segment = "approach"  # the hand met the object a little early
    rig.cell.abort_reason = f"{NOT_REACHED}: 0.027 rad off after settling"
    job_id = rig.submit(after="hold")
    job = rig.finish(job_id)
    assert job.status == "succeeded", job.reason
    assert _steps(rig, job_id)[2:5] == ["approach", "hand-close", "lift"]


def test_a_lift_held_short_of_its_goal_is_verified(rig: Rig) -> None:
    rig.cell.abort_segment = "lift"  # the load holds the arm a little short of the lift's goal
    rig.cell.abort_reason = f"{NOT_REACHED}: 0.029 rad off after settling"
    job = rig.finish(rig.submit())
    assert job.status == "succeeded", job.reason
    assert _steps(rig, job.id)[3:5] == ["hand-close", "lift"]
    assert BLOCKED == NOT_REACHED  # the API reads the driver's reason


def test_a_lift_stopped_for_another_reason_ends_the_job(rig: Rig) -> None:
    rig.cell.abort_segment = "lift"
    rig.cell.abort_reason = "watchdog: CAN position replies stopped"
    job = rig.finish(rig.submit())
    assert job.status == "aborted" and job.stage == "lift"
    assert "CAN position replies stopped" in job.reason


def test_a_scene_without_a_sensor_is_taken_only_when_no_complete_one_comes(rig: Rig) -> None:
    wait = SETTINGS.complete_scene_wait
    job_id = rig.submit(after="hold")
    assert rig.finish(job_id).timings["perceive"] < wait  # complete scenes: the first one
    rig.cell.sensors_missing, rig.cell.on_table = ["stereo"], True  # a new object, one sensor
    job = rig.finish(rig.submit(after="hold"))
    assert job.status == "succeeded", job.reason
    assert job.timings["perceive"] >= wait  # then a partial one rather than none
