"""Time parameterisation of joint paths within the WAM's velocity and acceleration limits.

A path is a polyline through joint-space waypoints (K, 7). It is cut at its corners (where the
direction turns by more than `CORNER_ANGLE`): the arm stops there. Each stretch between stops is
a cubic spline through its waypoints, taken no more than `SPLINE_STEP` apart along the polyline
(points are added on its straight pieces), so the spline keeps to the polyline that was checked
for collisions except for rounding its gentle bends. TOPP-RA (toppra) finds the fastest timing
along the spline, from rest to rest, with every joint within its velocity limit and within
`ACCELERATION_SHARE` of its acceleration limit (the rest is headroom for the driver's quintics
through the samples and for tracking); it is sampled every `dt` or a little less.

The dense Cartesian lines (approach, lift: an IK solution every centimetre) bend a little at every
waypoint. Timed as a polyline, passing each bend within one sample step, they had to creep along
at 0.1-0.3 rad/s: a 20 cm lift took 4-19 s.
"""

from __future__ import annotations

import itertools
import logging

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from stair_grasp.common.robot import params
from stair_grasp.schemas import TrajectorySegment

#: Sample period of the timed trajectories (s).
DEFAULT_DT = 0.02
#: Direction changes larger than this (rad) stop the arm at the waypoint.
CORNER_ANGLE = 0.1
#: The spline's knots lie at most this far apart (rad) along the polyline.
SPLINE_STEP = 0.05
#: The share of each joint's acceleration limit a timed path uses.
ACCELERATION_SHARE = 0.5
#: A stretch shorter than this (rad) is covered in one sample step (TOPP-RA fails below ~5e-9).
MIN_STRETCH = 1e-6

logging.getLogger("toppra").setLevel(logging.WARNING)  # it narrates every solve at INFO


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


def _densified(w: np.ndarray) -> np.ndarray:
    """The polyline w with points added on its pieces, none longer than SPLINE_STEP."""
    pieces = [w[:1]]
    for a, b in itertools.pairwise(w):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / SPLINE_STEP)))
        pieces.append(a + np.outer(np.arange(1, n + 1) / n, b - a))
    return np.concatenate(pieces)


def _time_stretch(
    w: np.ndarray, vmax: np.ndarray, amax: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (from 0) and positions of one stretch, rest to rest."""
    knots = _densified(w)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))])
    if s[-1] < MIN_STRETCH:  # too short for TOPP-RA's grid: one sample step covers it
        return np.array([0.0, dt]), np.stack([w[0], w[-1]])
    path = toppra.SplineInterpolator(s, knots)
    a = ACCELERATION_SHARE * amax
    limits = [
        toppra.constraint.JointVelocityConstraint(np.c_[-vmax, vmax]),
        toppra.constraint.JointAccelerationConstraint(np.c_[-a, a]),
    ]
    timed = toppra.algorithm.TOPPRA(
        limits, path, parametrizer="ParametrizeConstAccel"
    ).compute_trajectory()
    if timed is None:  # the limits are constant and positive: rest to rest is always feasible
        raise RuntimeError("TOPP-RA found no timing for a stretch of the path")
    duration = float(timed.duration)
    t = np.linspace(0.0, duration, max(2, int(np.ceil(duration / dt))) + 1)
    q = np.asarray(timed(t))
    q[0], q[-1] = w[0], w[-1]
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


def reversed_segment(segment: TrajectorySegment, name: str) -> TrajectorySegment:
    """The same motion run backwards, called `name`: the times as they are, the positions in
    reverse (the limits are symmetric, so the timing stays within them and as fast)."""
    positions = np.ascontiguousarray(segment.positions[::-1])
    return TrajectorySegment(name=name, times=segment.times, positions=positions)
