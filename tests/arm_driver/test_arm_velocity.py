"""The control loop's velocity filter under a jittery clock (no spikes from catch-up cycles) and
its torque law (gravity compensation outside the PID's limits)."""

from __future__ import annotations

import numpy as np

from stair_grasp.arm_driver.control import VELOCITY_LIMIT, commanded_torques, filtered_velocity
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.common.robot import params

SETTINGS = ArmDriverSettings()


def run(dqs: np.ndarray, dts: np.ndarray) -> np.ndarray:
    qd, out = np.zeros(7), []
    for dq, dt in zip(dqs, dts, strict=True):
        qd = filtered_velocity(qd, dq, dt, SETTINGS.period, SETTINGS.velocity_filter)
        out.append(qd)
    return np.array(out)


def test_lockstep_motion_sampled_in_bursts_never_looks_too_fast() -> None:
    # The simulator's lockstep moves the arm one period per cycle; under load the cycles come in
    # bursts (a fraction of a ms apart) and late ones (several ms).
    rng = np.random.default_rng(0)
    v, period, n = 1.0, SETTINGS.period, 5000
    dts = np.where(rng.random(n) < 0.3, rng.uniform(1e-4, 5e-4, n), rng.uniform(2e-3, 4e-3, n))
    qd = run(np.full((n, 7), v * period), dts)[50:]
    assert qd.max() <= v + 1e-9 < VELOCITY_LIMIT.min()
    assert qd.mean() > 0.6 * v


def test_motion_sampled_on_time_or_late_is_measured_exactly() -> None:
    rng = np.random.default_rng(1)
    v, n = 0.7, 400
    dts = SETTINGS.period * rng.uniform(1.0, 3.0, n)
    qd = run(np.outer(v * dts, np.ones(7)), dts)[60:]
    np.testing.assert_allclose(qd, v, rtol=1e-6)


def test_the_pid_output_alone_is_limited_not_the_gravity_compensation() -> None:
    gravity = np.array([0.0, 18.0, 0.2, -9.0, 0.0, -2.0, 0.0])  # about the folded home pose
    feedback = np.array([30.0, 10.0, -40.0, 0.0, 1.0, 0.0, -9.0])
    tau = commanded_torques(gravity, feedback)
    limit = params.WAM_TORQUE_LIMITS
    np.testing.assert_allclose(tau, gravity + np.clip(feedback, -limit, limit))
    assert tau[1] == 28.0 > limit[1]  # J2 can still lift the arm out of home
