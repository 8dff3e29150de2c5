"""Software safety: the watchdog of the control loop and the checks a trajectory must pass.

The watchdog turns trouble into actions. CAN position replies that stop (none for
`lost_replies_hold_after` seconds) -> PAUSE (the motion's setpoint stands still; it resumes when
they return). Missed control deadlines (many in a row) or one long stall,
a joint faster than allowed (for a few cycles in a row: one late sample is not a runaway), or the
commander's heartbeat lost while a trajectory runs -> HOLD (abort the motion, hold the current
position); trouble that outlasts `hold_before_idle`, or positions missing for
`lost_replies_idle_after` seconds -> IDLE (WAM pucks and safety module to idle). Silence is timed
on the clock, not counted in cycles: a loaded host's late cycles notice a cut bus no later.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from stair_grasp.arm_driver.errors import TrajectoryError
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import Trajectory
from stair_grasp.common.robot import params


class Action(Enum):
    NONE = "none"
    PAUSE = "pause"  # hold the setpoint where it is, the motion kept (it resumes after)
    HOLD = "hold"  # abort the motion, hold where the arm is
    IDLE = "idle"


#: Positions missing: the one cause that pauses a motion rather than aborting it (a simulator
#: starved of CPU, or a bus that comes back); it aborts only once it lasts to idle.
REPLIES_STOPPED = "CAN position replies stopped"


@dataclass
class Watchdog:
    """Counts trouble cycle by cycle; `check` says what the loop must do now and why."""

    settings: ArmDriverSettings
    missed_in_row: int = 0
    last_fresh: float | None = None  # when the last cycle had all 7 positions
    lost_since: float | None = None  # since when none has: the last fresh cycle, or the first
    fast_in_row: int = 0
    heartbeat_hold: bool = False
    since: dict[str, float] = field(default_factory=dict)

    def check(
        self,
        now: float,
        *,
        lateness: float,
        positions_ok: bool,
        too_fast: bool,
        tracking: bool,
        heartbeat_age: float,
    ) -> tuple[Action, list[str]]:
        s = self.settings
        missed = lateness > s.deadline_slack * s.period
        self.missed_in_row = self.missed_in_row + 1 if missed else 0
        if positions_ok:
            self.last_fresh, self.lost_since = now, None
        elif self.lost_since is None:
            self.lost_since = self.last_fresh if self.last_fresh is not None else now
        silent = self.silent_for(now)
        self.fast_in_row = self.fast_in_row + 1 if too_fast else 0
        heartbeat_lost = heartbeat_age > s.heartbeat_timeout
        self.heartbeat_hold = heartbeat_lost and (tracking or self.heartbeat_hold)
        causes = []
        if self.missed_in_row >= s.missed_cycles_to_hold:
            causes.append("missed control deadlines")
        elif lateness > s.max_stall:
            causes.append(f"control loop stalled for {lateness * 1e3:.0f} ms")
        if silent >= s.lost_replies_hold_after:
            causes.append(REPLIES_STOPPED)
        if self.fast_in_row >= s.fast_cycles_to_hold:
            causes.append("joint velocity over the limit")
        if self.heartbeat_hold:
            causes.append("lost the commander's heartbeat")
        for cause in list(self.since):
            if cause not in causes:
                del self.since[cause]
        for cause in causes:
            self.since.setdefault(cause, now)
        if not causes:
            return Action.NONE, []
        outlasted = any(now - t >= s.hold_before_idle for t in self.since.values())
        if outlasted or silent >= s.lost_replies_idle_after:
            return Action.IDLE, causes
        if causes == [REPLIES_STOPPED]:
            return Action.PAUSE, causes
        return Action.HOLD, causes

    def silent_for(self, now: float) -> float:
        """Seconds since the positions last came in complete (0 while they do)."""
        return 0.0 if self.lost_since is None else now - self.lost_since

    def reset(self) -> None:
        """Forget the trouble counted so far (after idling); how long the pucks have been
        silent is a fact, not a count, and stays."""
        self.missed_in_row = self.fast_in_row = 0
        self.heartbeat_hold = False
        self.since.clear()


#: rad a trajectory may pass a joint limit, or the start beyond one, by: the quintics between its
#: samples wiggle by up to 5e-8 rad where a joint holds still while its start offset fades out
#: (a pre_grasp from the home pose, refused for 3.1005 at J4 when it started at 3.1005).
LIMIT_SLACK = 1e-6


def check_trajectory(trajectory: Trajectory, current: np.ndarray, start_tolerance: float) -> None:
    """Refuse (TrajectoryError) a trajectory that leaves the joint limits or does not start here."""
    if trajectory.positions.shape[1] != params.N_JOINTS:
        raise TrajectoryError(f"a WAM trajectory has 7 joints, got {trajectory.positions.shape[1]}")
    offset = np.abs(trajectory.positions[0] - current)
    if offset.max() > start_tolerance:
        joint = int(offset.argmax())
        raise TrajectoryError(
            f"trajectory starts {offset.max():.3f} rad from the arm at joint {joint + 1} "
            f"(tolerance {start_tolerance:.3f})"
        )
    # An arm resting on a limit (the home pose does) may start a hair outside it: it may move
    # back in, never further out (but for the quintics' wiggle between samples, LIMIT_SLACK).
    lower = np.minimum(params.WAM_LOWER, trajectory.positions[0]) - LIMIT_SLACK
    upper = np.maximum(params.WAM_UPPER, trajectory.positions[0]) + LIMIT_SLACK
    pos, _, _ = trajectory.dense()
    outside = (pos < lower) | (pos > upper)
    if outside.any():
        sample, joint = (int(i) for i in np.argwhere(outside)[0])
        at, start = trajectory.dense_times()[sample], trajectory.positions[0, joint]
        raise TrajectoryError(
            f"trajectory leaves the limits of joint {joint + 1} "
            f"[{params.WAM_LOWER[joint]:.2f}, {params.WAM_UPPER[joint]:.2f}] rad: "
            f"{pos[sample, joint]:.4f} at {at:.2f} s (it starts at {start:.4f})"
        )
