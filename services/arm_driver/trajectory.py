"""Time-parameterised joint trajectories: quintic segments through waypoints, within limits.

Each segment between two waypoints is the quintic with the waypoints' positions, velocities and
accelerations at its ends, so position, velocity and acceleration are continuous. A waypoint's
velocity is the mean of its two neighbouring slopes, or zero where they differ in sign (no
overshoot); its acceleration is the central difference of those velocities; both are zero at the
ends (the arm starts and stops at rest). If the requested timing would exceed the velocity or
acceleration limits, the whole trajectory is slowed uniformly (time scaled by s: velocities / s,
accelerations / s²) until it fits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stair_grasp.arm_driver.errors import TrajectoryError

#: Where each segment is sampled for the limit checks, as shares of its time.
_CHECK_SHARES = np.linspace(0.0, 1.0, 24)


@dataclass(frozen=True)
class Trajectory:
    """Knot times (T,), positions, velocities and accelerations (T, n) of a piecewise quintic."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    scale: float = 1.0  # how much slower than requested it runs

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration), each (n,), at time t (clamped to the ends)."""
        t = min(max(float(t), 0.0), self.duration)
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2))
        s = (t - float(self.times[k])) / float(self.times[k + 1] - self.times[k])
        pos, vel, acc = self._segment(k, np.array([s]))
        return pos[0], vel[0], acc[0]

    def dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples of every segment: positions, velocities, accelerations, each (N, n)."""
        parts = [self._segment(k, _CHECK_SHARES) for k in range(len(self.times) - 1)]
        pos, vel, acc = (np.concatenate([p[i] for p in parts]) for i in range(3))
        return pos, vel, acc

    def dense_times(self) -> np.ndarray:
        """The times (N,) of `dense`'s samples."""
        starts, ends = self.times[:-1], self.times[1:]
        return np.concatenate(
            [a + _CHECK_SHARES * (b - a) for a, b in zip(starts, ends, strict=True)]
        )

    def _segment(self, k: int, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment k at normalised times s (m,) in [0, 1]: position, velocity, acceleration."""
        h = float(self.times[k + 1] - self.times[k])
        p0, p1 = self.positions[k], self.positions[k + 1]
        v0, v1 = self.velocities[k] * h, self.velocities[k + 1] * h  # per unit of s
        a0, a1 = self.accelerations[k] * h**2, self.accelerations[k + 1] * h**2
        # the quintic in s with these end values, as coefficients c0..c5 per joint
        d = p1 - p0 - v0 - a0 / 2
        dv = v1 - v0 - a0
        da = a1 - a0
        c3 = 10 * d - 4 * dv + da / 2
        c4 = -15 * d + 7 * dv - da
        c5 = 6 * d - 3 * dv + da / 2
        s = s[:, None]
        pos = p0 + s * (v0 + s * (a0 / 2 + s * (c3 + s * (c4 + s * c5))))
        vel = v0 + s * (a0 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
        acc = a0 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
        return pos, vel / h, acc / h**2


def knot_velocities(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Velocities at the knots: mean of neighbouring slopes, 0 at sign changes and at the ends."""
    slopes = np.diff(positions, axis=0) / np.diff(times)[:, None]
    v = np.zeros_like(positions)
    left, right = slopes[:-1], slopes[1:]
    v[1:-1] = np.where(left * right > 0, 0.5 * (left + right), 0.0)
    return v


def knot_accelerations(times: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """Accelerations at the knots: central differences of the knot velocities, 0 at the ends."""
    a = np.zeros_like(velocities)
    a[1:-1] = (velocities[2:] - velocities[:-2]) / (times[2:] - times[:-2])[:, None]
    return a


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
    velocities = knot_velocities(times, positions)
    accelerations = knot_accelerations(times, velocities)
    trajectory = Trajectory(times, positions, velocities, accelerations)
    _, vel, acc = trajectory.dense()
    v_ratio = float(np.max(np.abs(vel) / max_velocity))
    a_ratio = float(np.max(np.abs(acc) / max_acceleration))
    scale = max(1.0, v_ratio, np.sqrt(a_ratio)) * (1.0 + 1e-9)
    if scale <= 1.0 + 1e-9:
        return trajectory
    return Trajectory(times * scale, positions, velocities / scale, accelerations / scale**2, scale)


def minimum_time(
    start: np.ndarray, goal: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray
) -> Trajectory:
    """A single-segment move from start to goal, as fast as the limits allow."""
    times = np.array([0.0, 1e-3])
    return plan(times, np.stack([start, goal]), max_velocity, max_acceleration)
