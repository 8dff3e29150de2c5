"""Test helpers of the arm driver: a fake arm (pure numpy physics) behind the real virtual pucks
and socketcand server, all in the test's process (the MuJoCo simulator's side is arm_world.py)."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks
from stair_grasp.simulator.socketcand_server import SocketcandServer

GRAVITY = np.array([0.0, 8.0, 1.0, 4.0, 0.3, 0.3, 0.05])  # N m, of the fake pendulum joints


def fake_gravity(q: np.ndarray) -> np.ndarray:
    """The torque that holds the fake arm still: its 'gravity' pulls each joint toward 0."""
    return GRAVITY * np.sin(q)


class FakeArm:
    """Seven independent joints (I q'' = tau - G sin q - b q') and a hand whose fingers can be
    blocked. JointIO + HandIO, thread-safe. Clocked as the MuJoCo world's "period" lockstep:
    under torque the joints advance one control period per complete driver cycle
    (`control_cycle`), so a starved test process slows the world with the loop instead of
    letting it swing on under old torques; idle (braked) joints and the fingers move on the
    wall clock."""

    period = 0.002  # s the joints advance per control cycle under torque

    inertia = np.array([1.5, 1.5, 0.5, 0.5, 0.05, 0.05, 0.01])

    def __init__(self, q0: np.ndarray) -> None:
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(7)
        self.tau = np.zeros(7)
        self.idle = True
        self.speed_boost = 0.0  # added to monitored_speed, to provoke a velocity fault
        self.fingers = np.zeros(4)
        self.finger_target = np.zeros(4)
        self.finger_speed = np.zeros(4)
        self.finger_block = np.full(4, np.inf)
        self._lock = threading.Lock()
        self._t = time.monotonic()

    def _advance(self) -> None:
        """Catch the wall-clock parts up: the fingers, and the joints while idle."""
        now = time.monotonic()
        while self._t < now:
            dt = min(5e-4, now - self._t)
            if self.idle:
                self._step_joints(dt)
            step = np.clip(
                self.finger_target - self.fingers, -self.finger_speed * dt, self.finger_speed * dt
            )
            self.fingers = np.minimum(self.fingers + step, self.finger_block)
            self._t += dt

    def _step_joints(self, dt: float) -> None:
        applied = -40.0 * self.qd if self.idle else self.tau  # idle: windings brake
        qdd = (applied - fake_gravity(self.q) - 0.05 * self.qd) / self.inertia
        self.qd += qdd * dt
        self.q += self.qd * dt

    def control_cycle(self) -> None:
        """The pucks' `on_cycle`: one period of the joints under the cycle's torques."""
        with self._lock:
            self._advance()
            if not self.idle:
                for _ in range(4):
                    self._step_joints(self.period / 4)

    def joint_positions(self) -> np.ndarray:
        with self._lock:
            self._advance()
            return self.q.copy()

    def joint_velocities(self) -> np.ndarray:
        with self._lock:
            self._advance()
            return self.qd.copy()

    def monitored_speed(self) -> float:
        with self._lock:
            self._advance()
            return float(0.5 * np.abs(self.qd).sum()) + self.speed_boost

    def set_joint_torques(self, tau: np.ndarray) -> None:
        with self._lock:
            self._advance()
            self.tau, self.idle = np.array(tau, dtype=float), False

    def set_idle(self, braked: bool) -> None:
        with self._lock:
            self._advance()
            self.idle = True

    def finger_positions(self) -> np.ndarray:
        with self._lock:
            self._advance()
            return self.fingers.copy()

    def command_fingers(self, targets: np.ndarray, velocities: np.ndarray) -> None:
        with self._lock:
            self._advance()
            self.finger_target, self.finger_speed = np.array(targets), np.array(velocities)

    def stop_fingers(self) -> None:
        with self._lock:
            self._advance()
            self.finger_target, self.finger_speed = self.fingers.copy(), np.zeros(4)


@dataclass
class SimBus:
    arm: FakeArm
    pucks: VirtualPucks
    server: SocketcandServer
    settings: ArmDriverSettings


@contextlib.contextmanager
def running_sim(q0: np.ndarray, zeroed: bool = True) -> Iterator[SimBus]:
    """A fake arm at q0 behind virtual pucks and a socketcand server, and driver settings for it."""
    arm = FakeArm(q0)
    # Pucks, server and loop share one process (one GIL) here, so late cycles are common: these
    # tests are about behaviour, not timing (test_arm_mujoco runs two processes, as deployed).
    # The arm is clocked by the cycles, as the sim profile runs the MuJoCo world.
    puck_settings = PuckSettings(
        wake_time=0.02, auto_activate_after=0.1, heartbeat_timeout=0.25, zeroed=zeroed
    )
    pucks = VirtualPucks(arm, arm, puck_settings, on_cycle=arm.control_cycle)
    with SocketcandServer(pucks, port=0) as server:
        host, port = server.address
        settings = ArmDriverSettings(
            can_host=host,
            can_port=port,
            wake_time=0.05,
            heartbeat_timeout=0.3,
            missed_cycles_to_hold=1_000_000,  # the deadline watchdog has its own unit tests
            max_stall=10.0,
            trajectory_clock="cycles",
            reply_timeout=0.01,
        )
        yield SimBus(arm, pucks, server, settings)
