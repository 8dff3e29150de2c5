"""The 500 Hz control loop, as libbarrett runs it.

Each cycle: group GET P and the 7 replies; velocity by filtered differencing; joint PID around the
setpoint (a trajectory sample, or the held position) plus gravity compensation; torque limits;
two packed-torque frames; then, in the cycle's slack, every few cycles the safety module's MODE
or the hand's positions (on the loop's own thread: no other thread holds the bus while the loop
waits for it). A trajectory's time is the wall clock's since it started or, with
`trajectory_clock` "cycles" (a lockstep simulator), the period times the cycles run since (the
velocity then differenced over cycles too). Until the safety module is ACTIVE the setpoint follows
the arm, so activation is bumpless. The `Watchdog` decides hold and idle, on the wall clock.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stair_grasp.arm_driver.devices import Hand, SafetyModule, Wam
from stair_grasp.arm_driver.errors import CanLinkError, DeviceError, SafetyError
from stair_grasp.arm_driver.safety import Action, Watchdog, check_trajectory
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import Trajectory
from stair_grasp.common import barrett as bt
from stair_grasp.common import scheduling
from stair_grasp.common.robot import params

log = logging.getLogger(__name__)

SETTLE_TOLERANCE = 0.02  # rad: a trajectory is done when every joint is this close to its end
SETTLE_TIME = 1.0  # s after the trajectory's end to get there
PROGRESS_PERIOD = 0.1  # s between progress updates
VELOCITY_LIMIT = 1.5 * params.WAM_MAX_VELOCITY  # beyond this the watchdog holds
HAND_READ_EVERY = 5  # cycles between reads of the hand's positions (100 Hz)
PERIODS_KEPT = 65_536  # the last cycles' periods kept for the benchmark: two minutes' worth
#: How the reason of a motion that ended blocked short of its goal begins (the API reads it).
NOT_REACHED = "did not reach the goal"


@dataclass(frozen=True)
class LoopState:
    """One cycle's view of the arm (the mode names are those of `ArmState`)."""

    stamp: float
    seq: int
    positions: np.ndarray
    velocities: np.ndarray
    torques: np.ndarray
    mode: str
    faults: tuple[str, ...]
    active_command: str
    hand: np.ndarray  # F1, F2, F3, spread (rad) as last read; zeros without a hand


@dataclass(frozen=True)
class CommandUpdate:
    id: str
    state: str  # executing, succeeded, aborted, canceled
    progress: float = 0.0
    reason: str = ""
    max_error: float = 0.0


@dataclass
class _Motion:
    id: str
    trajectory: Trajectory
    started: float  # wall clock: when it started, moved on by the time it stood paused
    max_error: float = 0.0
    reported: float = 0.0
    cycles: int = 0  # control cycles run since it started, not counting those paused
    seen: float | None = None  # the last cycle's time (None: `started`)
    progress: float = 0.0


def commanded_torques(gravity: np.ndarray, feedback: np.ndarray) -> np.ndarray:
    """Gravity compensation plus the PID's output, the latter limited to WAM_TORQUE_LIMITS (as in
    libbarrett, whose wam7w control_signal_limit bounds the joint position controller, gravity
    compensation added after it): near home, J2's gravity alone is ~18 of its 20 N m. The pucks
    saturate the sum (PUCK_TORQUE_MAX), the safety module watches it (TL1/TL2)."""
    limit = params.WAM_TORQUE_LIMITS
    return np.asarray(np.asarray(gravity) + np.clip(feedback, -limit, limit))


def filtered_velocity(
    qd: np.ndarray, dq: np.ndarray, dt: float, period: float, alpha: float
) -> np.ndarray:
    """The velocity filter's next value: weight `alpha` on dq over dt, dt at least one control
    period. A cycle that follows the last one sooner (catching up after a late one) would
    otherwise divide a period's motion by a fraction of it: the simulator's lockstep moves the
    arm one period per cycle whenever the cycle comes, and on a robot that sample is one of a
    short burst, so the estimate dips a little instead of jumping several times over."""
    return np.asarray(alpha * dq / max(dt, period) + (1.0 - alpha) * qd)


class ControlLoop:
    """Runs the WAM at `settings.control_rate` on its own thread (scheduled as
    `settings.control_scheduling` asks); commands arrive from others."""

    def __init__(
        self,
        wam: Wam,
        safety_module: SafetyModule,
        settings: ArmDriverSettings,
        gravity: Callable[[np.ndarray], np.ndarray],
        on_update: Callable[[CommandUpdate], None] | None = None,
        hand: Hand | None = None,
    ) -> None:
        self.wam, self.safety_module, self.settings = wam, safety_module, settings
        self.hand = hand
        self._hand_q = np.zeros(4)
        self.gravity, self.on_update = gravity, on_update or (lambda _u: None)
        self.kp, self.kd, self.ki = params.WAM_KP, params.WAM_KD, params.WAM_KI
        self.watchdog = Watchdog(settings)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._motion: _Motion | None = None
        self._hold_q: np.ndarray | None = None
        self._integral = np.zeros(params.N_JOINTS)
        self._safety = bt.SafetyMode.IDLE
        self._dropped = False  # the safety module idled the arm on its own
        self._estopped = False
        self._last_heartbeat = 0.0
        self._faults: tuple[str, ...] = ()  # the watchdog's causes
        self._paused = False  # the watchdog paused the motion: its time stands still
        self._safety_faults: tuple[str, ...] = ()  # read back from the pendant after a drop
        self._state: LoopState | None = None
        self.periods: deque[float] = deque(maxlen=PERIODS_KEPT)
        self.cycles = self.missed = 0
        self._warned: dict[str, str] = {}

    # --- commands (any thread) -----------------------------------------------------------------

    def start(self) -> None:
        q = self.wam.read_positions(self.settings.property_timeout)
        if q is None:
            raise CanLinkError("WAM pucks do not answer GET P")
        self._publish_state(q, np.zeros_like(q), np.zeros_like(q), 0)
        gc.freeze()  # what exists now is never collected: full collections stay short
        self._thread = threading.Thread(
            target=self._run, args=(q,), name="arm-control", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def state(self) -> LoopState:
        with self._lock:
            assert self._state is not None
            return self._state

    def heartbeat(self) -> None:
        self._last_heartbeat = time.monotonic()

    def run_trajectory(self, command_id: str, trajectory: Trajectory) -> None:
        """Start tracking `trajectory` now; TrajectoryError/SafetyError if it may not run."""
        state = self.state()
        if state.mode not in ("hold", "tracking"):
            raise SafetyError(f"the arm is {state.mode}, not active: it cannot move")
        check_trajectory(trajectory, state.positions, self.settings.start_tolerance)
        with self._lock:
            previous, now = self._motion, time.monotonic()
            self._motion = _Motion(command_id, trajectory, now, reported=now)
            self._last_heartbeat = max(self._last_heartbeat, now)
        if previous is not None:
            self.on_update(
                CommandUpdate(previous.id, "canceled", reason=f"replaced by {command_id}")
            )

    def cancel(self, command_id: str = "", reason: str = "canceled") -> bool:
        """Stop the motion `command_id` (any, if empty) and hold where the arm is."""
        with self._lock:
            motion = self._motion
            if motion is None or (command_id and motion.id != command_id):
                return False
            self._motion, self._hold_q = None, None
        self.on_update(
            CommandUpdate(motion.id, "canceled", reason=reason, max_error=motion.max_error)
        )
        return True

    def estop(self, reason: str) -> None:
        """E-stop: abort the motion, safety module to ESTOP (the pendant must release it)."""
        log.warning("e-stop: %s", reason)
        self._abort(f"e-stop: {reason}")
        self._estopped = True
        try:
            self.safety_module.estop()
            self.wam.idle()
        except CanLinkError:
            log.exception("could not send the e-stop frames")

    # --- the loop ------------------------------------------------------------------------------

    def _run(self, q: np.ndarray) -> None:
        scheduling.apply_to_this_thread(self.settings.control_scheduling)
        period, alpha = self.settings.period, self.settings.velocity_filter
        by_cycles = self.settings.trajectory_clock == "cycles"
        q_prev, qd = q, np.zeros_like(q)
        last_start = sampled = deadline = time.monotonic()
        sampled_cycle = -1
        while not self._stop.is_set():
            deadline += period
            now = time.monotonic()
            self.periods.append(now - last_start)
            last_start = now
            q_new = self._read_positions()
            if q_new is not None:
                dt = (self.cycles - sampled_cycle) * period if by_cycles else now - sampled
                qd = filtered_velocity(qd, q_new - q_prev, dt, period, alpha)
                q_prev, sampled, sampled_cycle = q_new, now, self.cycles
            tau = self._control(now, q_prev, qd, q_new is not None)
            self._poll_after_torques(q_new is not None)
            self._publish_state(q_prev, qd, tau, self.cycles)
            self.cycles += 1
            lateness = time.monotonic() - deadline
            if lateness > self.settings.deadline_slack * period:
                self.missed += 1
                deadline = max(deadline, time.monotonic() - period)  # do not try to catch up
            self._supervise(now, lateness, q_new is not None, qd)
            time.sleep(max(0.0, deadline - time.monotonic()))

    def _read_positions(self) -> np.ndarray | None:
        try:
            q = self.wam.read_positions(self.settings.reply_timeout)
        except CanLinkError as exc:
            self._warn_once("read", f"CAN error in the control loop: {exc}")
            return None
        if q is not None and self._warned:
            log.info("CAN link back after: %s", "; ".join(self._warned.values()))
            self._warned.clear()
        return q

    def _poll_after_torques(self, answered: bool) -> None:
        """The cycle's slower reads, once its torques are out (they do not delay them): the
        safety module's MODE every `safety_poll_every` cycles, the hand's positions every
        HAND_READ_EVERY cycles (never in the same cycle; not when the WAM did not answer: a
        silent bus would only make the cycle wait longer)."""
        if self.cycles % self.settings.safety_poll_every == 0:
            self._poll_safety()
        elif answered and self.hand is not None and self.cycles % HAND_READ_EVERY == 1:
            try:
                hand_q = self.hand.positions(self.settings.reply_timeout)
            except CanLinkError:
                return  # one lost read: the next comes a few cycles later
            if hand_q is not None:
                self._hand_q = hand_q

    def _warn_once(self, key: str, message: str) -> None:
        """Log a CAN problem once, not at 500 Hz; it is logged again after the link recovers."""
        if key not in self._warned:
            self._warned[key] = message
            log.warning("%s", message)

    def _poll_safety(self) -> None:
        try:
            mode = self.safety_module.mode(self.settings.reply_timeout)
        except CanLinkError:
            return  # one lost poll is not a fault; the next one decides
        if self._safety == bt.SafetyMode.ACTIVE and mode != bt.SafetyMode.ACTIVE:
            self._dropped = True
            self._safety_faults = tuple(f"safety module: {f} fault" for f in self._read_faults())
            what = ", ".join(self._safety_faults) or "no fault shown on the pendant"
            self._abort(f"the safety module dropped the arm to idle ({what})")
        if mode == bt.SafetyMode.ACTIVE:
            self._dropped, self._safety_faults = False, ()
        if mode != bt.SafetyMode.ESTOP:
            self._estopped = False
        self._safety = mode

    def _read_faults(self) -> list[str]:
        try:
            return self.safety_module.pendant().faults()
        except (CanLinkError, DeviceError) as exc:
            log.warning("could not read the pendant state: %s", exc)
            return []

    def _control(self, now: float, q: np.ndarray, qd: np.ndarray, fresh: bool) -> np.ndarray:
        if self._safety == bt.SafetyMode.ESTOP or self._estopped:
            return np.zeros_like(q)
        active = self._safety == bt.SafetyMode.ACTIVE
        with self._lock:
            motion = self._motion
            if not active or self._hold_q is None:
                self._hold_q = q.copy()
            if not active:
                self._integral[:] = 0.0
        q_d, qd_d = self._setpoint(now, q, motion)
        error = q_d - q
        if fresh and active:
            self._integral += error * self.settings.period
        feedback = np.clip(
            self.ki * self._integral,
            -0.2 * params.WAM_TORQUE_LIMITS,
            0.2 * params.WAM_TORQUE_LIMITS,
        )
        if fresh:
            feedback = feedback + self.kp * error + self.kd * (qd_d - qd)
        tau = commanded_torques(self.gravity(q), feedback)
        try:
            self.wam.send_torques(tau)
        except CanLinkError as exc:
            self._warn_once("send", f"could not send torques: {exc}")
        return tau

    def _setpoint(
        self, now: float, q: np.ndarray, motion: _Motion | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if motion is None:
            assert self._hold_q is not None
            return self._hold_q, np.zeros_like(q)
        t = self._motion_time(now, motion)
        q_d, qd_d, _ = motion.trajectory.sample(t)
        motion.progress = min(1.0, t / motion.trajectory.duration)
        if self._paused:
            return q_d, np.zeros_like(q)
        error = float(np.max(np.abs(q_d - q)))
        motion.max_error = (
            max(motion.max_error, error) if t <= motion.trajectory.duration else motion.max_error
        )
        duration = motion.trajectory.duration
        if t >= duration:
            final_error = float(np.max(np.abs(motion.trajectory.positions[-1] - q)))
            if final_error < SETTLE_TOLERANCE or t > duration + SETTLE_TIME:
                self._finish(motion, final_error)
        elif now - motion.reported >= PROGRESS_PERIOD:
            motion.reported = now
            self.on_update(
                CommandUpdate(motion.id, "executing", t / duration, max_error=motion.max_error)
            )
        return q_d, qd_d

    def _motion_time(self, now: float, motion: _Motion) -> float:
        """The trajectory's time at this cycle; it stands still while the motion is paused."""
        if self.settings.trajectory_clock == "cycles":
            t = motion.cycles * self.settings.period
            motion.cycles += not self._paused
            return t
        if self._paused:
            motion.started += now - (motion.started if motion.seen is None else motion.seen)
        motion.seen = now
        return now - motion.started

    def _finish(self, motion: _Motion, final_error: float) -> None:
        """End the motion: hold at its goal when reached, else where the arm stopped (something
        blocks it: pressing on toward the goal would only push harder)."""
        reached = final_error < SETTLE_TOLERANCE
        with self._lock:
            if self._motion is not motion:
                return
            self._motion = None
            self._hold_q = motion.trajectory.positions[-1].copy() if reached else None
        if reached:
            self.on_update(CommandUpdate(motion.id, "succeeded", 1.0, max_error=motion.max_error))
        else:
            reason = f"{NOT_REACHED}: {final_error:.3f} rad off after settling"
            self.on_update(CommandUpdate(motion.id, "aborted", 1.0, reason, motion.max_error))

    def _supervise(self, now: float, lateness: float, fresh: bool, qd: np.ndarray) -> None:
        with self._lock:
            tracking = self._motion is not None
        action, causes = self.watchdog.check(
            now,
            lateness=lateness,
            positions_ok=fresh,
            too_fast=bool((np.abs(qd) > VELOCITY_LIMIT).any()),
            tracking=tracking,
            heartbeat_age=now - self._last_heartbeat,
        )
        if causes != list(self._faults):
            if causes:
                log.warning("watchdog: %s -> %s", ", ".join(causes), action.value)
            self._faults = tuple(causes)
        self._pause(action is Action.PAUSE, causes)
        if action is Action.HOLD and tracking:
            self._abort("; ".join(causes))
        elif action is Action.IDLE and self._safety == bt.SafetyMode.ACTIVE:
            self._abort("; ".join(causes))
            log.warning("watchdog: idling the arm (%s)", ", ".join(causes))
            try:
                self.wam.idle()
                self.safety_module.idle()
            except CanLinkError as exc:
                self._warn_once("idle", f"could not idle the arm: {exc}")
            self._safety = bt.SafetyMode.IDLE
            self.watchdog.reset()

    def _pause(self, paused: bool, causes: list[str]) -> None:
        """Pause or resume the motion; the commander hears of a pause (and the motion goes on
        being reported as executing)."""
        if paused == self._paused:
            return
        self._paused = paused
        motion = self._motion
        if motion is None:
            return
        reason = f"paused: {'; '.join(causes)}" if paused else "resumed"
        log.warning("motion %s %s", motion.id, reason)
        self.on_update(
            CommandUpdate(motion.id, "executing", motion.progress, reason, motion.max_error)
        )

    def _abort(self, reason: str) -> None:
        with self._lock:
            motion, self._motion, self._hold_q = self._motion, None, None
        if motion is not None:
            self.on_update(
                CommandUpdate(motion.id, "aborted", reason=reason, max_error=motion.max_error)
            )

    def _mode(self) -> str:
        silent = self.watchdog.silent_for(time.monotonic())
        if silent >= self.settings.lost_replies_idle_after:
            return "disconnected"
        if self._safety == bt.SafetyMode.ESTOP or self._estopped:
            return "estop"
        if self._safety != bt.SafetyMode.ACTIVE:
            return "fault" if self._dropped else "idle"
        return "tracking" if self._motion is not None else "hold"

    def _publish_state(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, seq: int) -> None:
        motion = self._motion
        state = LoopState(
            stamp=time.time(),
            seq=seq,
            positions=q.copy(),
            velocities=qd.copy(),
            torques=tau.copy(),
            mode=self._mode(),
            faults=self._faults + self._safety_faults,
            active_command=motion.id if motion is not None else "",
            hand=self._hand_q,
        )
        with self._lock:
            self._state = state
