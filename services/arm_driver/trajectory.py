"""Time-parameterised joint trajectories: quintic segments through waypoints, within limits.

Each segment between two waypoints is a quintic with the waypoints' positions and velocities and
zero acceleration at both ends (so acceleration is continuous). A waypoint's velocity is the mean
of its two neighbouring slopes, or zero where they differ in sign (no overshoot) and at both ends.
If the requested timing would exceed the velocity or acceleration limits, the whole trajectory is
slowed uniformly (time scaled by s: velocities / s, accelerations / s²) until it fits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stair_grasp.arm_driver.errors import TrajectoryError

_CHECK_SAMPLES = 24  # per segment, for the limit checks


@dataclass(frozen=True)
class Trajectory:
    """Knot times (T,), positions (T, n) and velocities (T, n) of a piecewise quintic."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    scale: float = 1.0  # how much slower than requested it runs

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (n,), at time t (clamped to the ends)."""
        t = min(max(float(t), 0.0), self.duration)
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2))
        h = float(self.times[k + 1] - self.times[k])
        s = (t - float(self.times[k])) / h
        p0, p1 = self.positions[k], self.positions[k + 1]
        v0, v1 = self.velocities[k], self.velocities[k + 1]
        return _quintic(p0, p1, v0, v1, h, np.array([s]))

    def dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples of every segment: positions, velocities, accelerations, each (N, n)."""
        s = np.linspace(0.0, 1.0, _CHECK_SAMPLES)
        parts = [
            _quintic(
                self.positions[k], self.positions[k + 1], self.velocities[k],
                self.velocities[k + 1], float(self.times[k + 1] - self.times[k]), s, batch=True,
            )
            for k in range(len(self.times) - 1)
        ]  # fmt: skip
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]


def _quintic(
    p0: np.ndarray, p1: np.ndarray, v0: np.ndarray, v1: np.ndarray, h: float, s: np.ndarray,
    batch: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The quintic Hermite segment (zero end accelerations) at normalised times s in [0, 1]."""
    s = s[:, None]
    s2, s3, s4, s5 = s**2, s**3, s**4, s**5
    h3 = 10 * s3 - 15 * s4 + 6 * s5  # blends p0 -> p1
    b0 = s - 6 * s3 + 8 * s4 - 3 * s5  # carries v0
    b1 = -4 * s3 + 7 * s4 - 3 * s5  # carries v1
    dh3 = 30 * s2 - 60 * s3 + 30 * s4
    db0 = 1 - 18 * s2 + 32 * s3 - 15 * s4
    db1 = -12 * s2 + 28 * s3 - 15 * s4
    ddh3 = 60 * s - 180 * s2 + 120 * s3
    ddb0 = -36 * s + 96 * s2 - 60 * s3
    ddb1 = -24 * s + 84 * s2 - 60 * s3
    dp = p1 - p0
    pos = p0 + h3 * dp + h * (b0 * v0 + b1 * v1)
    vel = dh3 * dp / h + db0 * v0 + db1 * v1
    acc = ddh3 * dp / h**2 + (ddb0 * v0 + ddb1 * v1) / h
    if batch:
        return pos, vel, acc
    return pos[0], vel[0], acc[0]


def knot_velocities(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Velocities at the knots: mean of neighbouring slopes, 0 at sign changes and at the ends."""
    slopes = np.diff(positions, axis=0) / np.diff(times)[:, None]
    v = np.zeros_like(positions)
    left, right = slopes[:-1], slopes[1:]
    v[1:-1] = np.where(left * right > 0, 0.5 * (left + right), 0.0)
    return v


def plan(
    times: np.ndarray, positions: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray
) -> Trajectory:
    """The trajectory through `positions` (T, n) at `times` (T,), slowed to fit the limits."""
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    if positions.ndim != 2 or len(times) != len(positions) or len(times) < 2:
        raise TrajectoryError(
            f"need T >= 2 times and (T, n) positions, got {times.shape}, {positions.shape}"
        )
    if not (np.isfinite(times).all() and np.isfinite(positions).all()):
        raise TrajectoryError("trajectory has non-finite values")
    if times[0] != 0.0 or (np.diff(times) <= 0).any():
        raise TrajectoryError("times must start at 0 and strictly increase")
    trajectory = Trajectory(times, positions, knot_velocities(times, positions))
    _, vel, acc = trajectory.dense()
    v_ratio = float(np.max(np.abs(vel) / max_velocity))
    a_ratio = float(np.max(np.abs(acc) / max_acceleration))
    scale = max(1.0, v_ratio, np.sqrt(a_ratio)) * (1.0 + 1e-9)
    if scale <= 1.0 + 1e-9:
        return trajectory
    return Trajectory(times * scale, positions, trajectory.velocities / scale, scale)


def minimum_time(
    start: np.ndarray, goal: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray
) -> Trajectory:
    """A single-segment move from start to goal, as fast as the limits allow."""
    times = np.array([0.0, 1e-3])
    return plan(times, np.stack([start, goal]), max_velocity, max_acceleration)
