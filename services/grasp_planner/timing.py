"""Time parameterisation of joint paths within the WAM's velocity and acceleration limits.

A path is a polyline through joint-space waypoints (K, 7). It is cut at its corners (where the
direction turns by more than `CORNER_ANGLE`): the arm stops there. Each stretch between stops
runs a trapezoidal speed profile (a triangle when it is too short to reach full speed) along its
arc length s, sampled every `dt` or a little less. The limits are met per joint:

- speed: ds/dt * |dq_j/ds| <= v_j on every piece of the stretch;
- tangential acceleration: d2s/dt2 * |dq_j/ds| <= a_j / 2;
- the small turns left inside a stretch: passing one changes joint j's velocity by
  ds/dt * |du_j| (u the unit direction) within one sample step, held to a_j / 2 as well,
so the positions' second differences stay within the acceleration limits.
The arm driver interpolates through the samples (quintics); they are dense enough that it follows
this profile.
"""

from __future__ import annotations

import itertools

import numpy as np

from stair_grasp.common.robot import params
from stair_grasp.schemas import TrajectorySegment

#: Sample period of the timed trajectories (s).
DEFAULT_DT = 0.02
#: Direction changes larger than this (rad) stop the arm at the waypoint.
CORNER_ANGLE = 0.1
_EPS = 1e-12


def _check(waypoints: np.ndarray, vmax: np.ndarray, amax: np.ndarray, dt: float) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[1] != params.N_JOINTS or len(w) < 1 or not np.all(np.isfinite(w)):
        raise ValueError(f"waypoints must be finite, shape (K >= 1, 7), got {np.shape(waypoints)}")
    if vmax.shape != (params.N_JOINTS,) or amax.shape != (params.N_JOINTS,):
        raise ValueError("velocity and acceleration limits must have shape (7,)")
    if np.any(vmax <= 0) or np.any(amax <= 0) or not dt > 0:
        raise ValueError("limits and dt must be positive")
    return w


def _stretches(w: np.ndarray) -> list[np.ndarray]:
    """The path without repeated waypoints, cut at its corners (each piece >= 2 waypoints)."""
    keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9])
    w = w[keep]
    if len(w) < 2:
        return []
    d = np.diff(w, axis=0)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0))
    cuts = [0, *(np.flatnonzero(turn > CORNER_ANGLE) + 1).tolist(), len(w) - 1]
    return [w[a : b + 1] for a, b in itertools.pairwise(cuts)]


def _time_stretch(
    w: np.ndarray, vmax: np.ndarray, amax: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (from 0) and positions of one stretch, rest to rest."""
    d = np.diff(w, axis=0)
    lengths = np.linalg.norm(d, axis=1)
    u = np.abs(d / lengths[:, None])
    s_knots = np.concatenate([[0.0], np.cumsum(lengths)])
    total = float(s_knots[-1])
    speed = float(np.min(vmax / np.maximum(u.max(axis=0), _EPS)))
    accel = float(np.min(amax / 2 / np.maximum(u.max(axis=0), _EPS)))
    if len(d) > 1:
        du = np.abs(np.diff(d / lengths[:, None], axis=0)).max(axis=0)
        # A sample step is at least dt / 2 (see the count below).
        speed = min(speed, float(np.min(amax / 2 * (dt / 2) / np.maximum(du, _EPS))))
    t_ramp = speed / accel
    if speed * t_ramp >= total:  # triangle: never reaches full speed
        t_ramp = float(np.sqrt(total / accel))
        speed = accel * t_ramp
    duration = 2 * t_ramp + (total - speed * t_ramp) / speed
    n = max(2, int(np.ceil(duration / dt)))
    t = np.linspace(0.0, duration, n + 1)
    left = duration - t
    s = np.where(
        t < t_ramp,
        0.5 * accel * t**2,
        np.where(
            left < t_ramp,
            total - 0.5 * accel * left**2,
            0.5 * accel * t_ramp**2 + speed * (t - t_ramp),
        ),
    )
    s = np.clip(s, 0.0, total)
    q = np.stack([np.interp(s, s_knots, w[:, j]) for j in range(w.shape[1])], axis=1)
    return t, q


def time_path(
    waypoints: np.ndarray,
    max_velocity: np.ndarray = params.WAM_MAX_VELOCITY,
    max_acceleration: np.ndarray = params.WAM_MAX_ACCELERATION,
    dt: float = DEFAULT_DT,
) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) from 0, strictly increasing, and positions (T, 7) along the path (K, 7).

    A path that does not move (one waypoint, or all equal) holds still for one sample.
    """
    vmax = np.asarray(max_velocity, dtype=float)
    amax = np.asarray(max_acceleration, dtype=float)
    w = _check(waypoints, vmax, amax, float(dt))
    stretches = _stretches(w)
    if not stretches:
        return np.array([0.0, dt]), np.stack([w[0], w[0]])
    times, positions, offset = [np.zeros(1)], [stretches[0][:1]], 0.0
    for stretch in stretches:
        t, q = _time_stretch(stretch, vmax, amax, float(dt))
        times.append(offset + t[1:])
        positions.append(q[1:])
        offset += float(t[-1])
    return np.concatenate(times), np.concatenate(positions)


def timed_segment(
    name: str,
    waypoints: np.ndarray,
    max_velocity: np.ndarray = params.WAM_MAX_VELOCITY,
    max_acceleration: np.ndarray = params.WAM_MAX_ACCELERATION,
    dt: float = DEFAULT_DT,
) -> TrajectorySegment:
    """The path (K, 7) as a named, timed `schemas.TrajectorySegment`."""
    times, positions = time_path(waypoints, max_velocity, max_acceleration, dt)
    return TrajectorySegment(name=name, times=times, positions=positions)
