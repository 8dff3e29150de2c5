"""Closed-form inverse kinematics of the WAM 7-DOF, vectorised over many targets at once.

The WAM's shoulder axes J1-J3 meet at the base origin and its wrist axes J5-J7 meet at the wrist
centre, so with J3's angle given (the redundancy parameter) the rest has closed form:

1. wrist centre W = flange position - d7 * flange z;
2. the elbow J4 from |W| (|W|^2 = K + A cos q4 + B sin q4: two branches);
3. with the DH table's alphas, R(J1) R(J2) collapses to Rz(q1) Ry(q2), so q2 follows from W's height
   (two branches) and q1 from its bearing;
4. the wrist's rotation R4^T R7 = Rz(q5) Ry(q6) Rz(q7): ZYZ Euler angles (two branches).

Every target therefore gets up to 8 solutions per J3 sample; each angle is wrapped into its joint
range (every WAM range is shorter than 2 pi, so at most one wrap fits) and solutions outside the
limits are marked invalid. The forward direction is Pinocchio's job
(`stair_grasp.common.robot.model`): the tests check every solution against it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pinocchio as pin

from stair_grasp.common.robot import model, params

#: Solutions per J3 sample: elbow (2) x shoulder (2) x wrist (2).
BRANCHES = 8
#: Default J3 samples: the redundancy parameter spread over its range.
DEFAULT_REDUNDANCY = np.linspace(params.WAM_LOWER[2], params.WAM_UPPER[2], 15)
#: Below this sin(q6) the wrist is singular: q5 is set to 0 and q7 takes the whole rotation.
_WRIST_SINGULAR = 1e-9
#: Rounding allowed past a joint limit (radians); such angles are set onto the limit.
_LIMIT_SLACK = 1e-9
#: Targets solved per batch (bounds the temporary arrays to a few tens of MB).
_BATCH = 2048

_DH = params.WAM_DH
_EXPECTED_ALPHA = (-np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0)
if (
    not np.allclose([r.alpha for r in _DH], _EXPECTED_ALPHA)
    or any(_DH[i].a or _DH[i].d for i in (0, 1, 5))
    or _DH[3].d
    or _DH[4].a
    or _DH[6].a
):
    raise ImportError("params.WAM_DH no longer has the WAM's structure this closed form assumes")

_A3, _D3, _A4, _D5, _D7 = _DH[2].a, _DH[2].d, _DH[3].a, _DH[4].d, _DH[6].d
_K = _A3**2 + _A4**2 + _D3**2 + _D5**2
_ELBOW_A = 2 * (_A3 * _A4 + _D3 * _D5)
_ELBOW_B = 2 * (_A3 * _D5 - _D3 * _A4)
_ELBOW_R = np.hypot(_ELBOW_A, _ELBOW_B)
_ELBOW_PHI = np.arctan2(_ELBOW_B, _ELBOW_A)


@lru_cache(maxsize=1)
def palm_in_flange() -> np.ndarray:
    """The palm frame in the flange frame (4, 4), read from the robot model."""
    arm = model.arm_model()
    data = arm.createData()
    pin.framesForwardKinematics(arm, data, np.zeros(arm.nq))
    flange = data.oMf[arm.getFrameId(model.FLANGE_FRAME)]
    palm = data.oMf[arm.getFrameId(model.PALM_FRAME)]
    return np.array((flange.inverse() * palm).homogeneous, dtype=float)


def _rz(t: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(t), np.sin(t), np.zeros_like(t), np.ones_like(t)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def _ry(t: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(t), np.sin(t), np.zeros_like(t), np.ones_like(t)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def _rx(alpha: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _check_poses(poses: np.ndarray) -> np.ndarray:
    T = np.asarray(poses, dtype=float)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (N, 4, 4), got {np.shape(poses)}")
    if not np.all(np.isfinite(T)):
        raise ValueError("poses contain non-finite values")
    R = T[:, :3, :3]
    if not np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-6):
        raise ValueError("pose rotations are not orthonormal")
    return T


def _wrap(q: np.ndarray, lower: np.ndarray | float) -> np.ndarray:
    """Angles moved by whole turns into [lower, lower + 2 pi), rounding below lower kept."""
    start = lower - _LIMIT_SLACK
    return np.asarray(start + np.mod(q - start, 2 * np.pi))


def _solve_batch(flange: np.ndarray, q3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solutions (N, M, 2, 2, 2, 7) and their validity for flange poses (N, 4, 4)."""
    n, m = len(flange), len(q3)
    R7, p7 = flange[:, :3, :3], flange[:, :3, 3]
    W = p7 - _D7 * R7[:, :, 2]  # wrist centre (N, 3)

    # Elbow: |W|^2 = K + A cos q4 + B sin q4.
    cos_rel = (np.einsum("ij,ij->i", W, W) - _K) / _ELBOW_R
    reach = np.abs(cos_rel) <= 1.0
    delta = np.arccos(np.clip(cos_rel, -1.0, 1.0))
    q4 = _ELBOW_PHI + np.stack([delta, -delta], -1)  # (N, 2)

    # u: W in the frame after J2, as a function of q3 and q4: u = Rz(q3) (e, 0, f).
    c4, s4 = np.cos(q4), np.sin(q4)
    e = _A3 + _A4 * c4 + _D5 * s4  # (N, 2)
    f = _D3 - _A4 * s4 + _D5 * c4
    c3, s3 = np.cos(q3), np.sin(q3)
    ux = e[:, None, :] * c3[None, :, None]  # (N, M, 2)
    uy = e[:, None, :] * s3[None, :, None]
    uz = np.broadcast_to(f[:, None, :], ux.shape)

    # Shoulder: Rz(q1) Ry(q2) u = W. Height: -sin(q2) ux + cos(q2) uz = Wz.
    r = np.hypot(ux, uz)
    psi = np.arctan2(ux, uz)
    cos2 = W[:, None, None, 2] / r
    height_ok = np.abs(cos2) <= 1.0
    gamma = np.arccos(np.clip(cos2, -1.0, 1.0))
    q2 = -psi[..., None] + np.stack([gamma, -gamma], -1)  # (N, M, 2, 2)
    px = np.cos(q2) * ux[..., None] + np.sin(q2) * uz[..., None]
    py = np.broadcast_to(uy[..., None], px.shape)
    q1 = np.arctan2(W[:, None, None, None, 1], W[:, None, None, None, 0]) - np.arctan2(py, px)

    # The wrist's rotation M47 = R04^T R7 with R04 = Rz(q1) Ry(q2) R24(q3, q4).
    q3b = np.broadcast_to(q3[None, :, None, None], q1.shape)
    q4b = np.broadcast_to(q4[:, None, :, None], q1.shape)
    R24 = _rz(q3[None, :, None]) @ _rx(_DH[2].alpha) @ _rz(q4[:, None, :]) @ _rx(_DH[3].alpha)
    R02 = _rz(q1) @ _ry(q2)  # (N, M, 2, 2, 3, 3)
    M47 = np.swapaxes(R24, -1, -2)[:, :, :, None] @ (
        np.swapaxes(R02, -1, -2) @ R7[:, None, None, None]
    )

    # Wrist: M47 = Rz(q5) Ry(q6) Rz(q7), both signs of sin(q6); at sin(q6) = 0 only q5 + q7
    # counts, and q5 = 0 there.
    sign = np.array([1.0, -1.0])
    s6 = np.hypot(M47[..., 0, 2], M47[..., 1, 2])[..., None] * sign  # (..., 2)
    q6 = np.arctan2(s6, M47[..., None, 2, 2])
    singular = np.abs(s6) < _WRIST_SINGULAR
    q5 = np.where(
        singular, 0.0, np.arctan2(M47[..., None, 1, 2] * sign, M47[..., None, 0, 2] * sign)
    )
    q7 = np.where(
        singular,
        np.arctan2(M47[..., None, 1, 0], M47[..., None, 0, 0]),
        np.arctan2(M47[..., None, 2, 1] * sign, -M47[..., None, 2, 0] * sign),
    )

    shape = (n, m, 2, 2, 2)
    q = np.stack(
        [
            np.broadcast_to(q1[..., None], shape),
            np.broadcast_to(q2[..., None], shape),
            np.broadcast_to(q3b[..., None], shape),
            np.broadcast_to(q4b[..., None], shape),
            q5,
            q6,
            q7,
        ],
        -1,
    )
    q = _wrap(q, params.WAM_LOWER)
    valid = np.all(q <= params.WAM_UPPER + _LIMIT_SLACK, axis=-1)
    q = np.clip(q, params.WAM_LOWER, params.WAM_UPPER)
    valid &= reach[:, None, None, None, None] & height_ok[..., None, None]
    return q, valid


def ik_flange(
    flange_poses: np.ndarray, redundancy: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Every joint solution within limits that puts the flange (DH frame 7) at each pose.

    flange_poses: (N, 4, 4) in `base`; redundancy: (M,) J3 angles to sample (default
    DEFAULT_REDUNDANCY). Returns q of shape (N, M * BRANCHES, 7) and valid (N, M * BRANCHES):
    rows where valid is False hold no solution (their angles are meaningless).
    """
    T = _check_poses(flange_poses)
    q3 = DEFAULT_REDUNDANCY if redundancy is None else np.asarray(redundancy, dtype=float)
    if q3.ndim != 1 or len(q3) == 0 or not np.all(np.isfinite(q3)):
        raise ValueError(f"redundancy must be a non-empty 1-D array of angles, got {q3.shape}")
    q3 = np.clip(_wrap(q3, params.WAM_LOWER[2]), params.WAM_LOWER[2], None)
    s = len(q3) * BRANCHES
    q_out = np.empty((len(T), s, params.N_JOINTS))
    valid_out = np.empty((len(T), s), dtype=bool)
    for start in range(0, len(T), _BATCH):
        stop = min(start + _BATCH, len(T))
        q, valid = _solve_batch(T[start:stop], q3)
        q_out[start:stop] = q.reshape(stop - start, s, params.N_JOINTS)
        valid_out[start:stop] = valid.reshape(stop - start, s)
    return q_out, valid_out


def ik_palm(
    palm_poses: np.ndarray, redundancy: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Every joint solution within limits that puts the palm frame at each pose.

    palm_poses: (N, 4, 4) palm frames (conventions.md) in `base`. Same returns as `ik_flange`:
    q (N, M * BRANCHES, 7), valid (N, M * BRANCHES).
    """
    T = _check_poses(palm_poses)
    return ik_flange(T @ np.linalg.inv(palm_in_flange()), redundancy)


def choose_solution(
    q: np.ndarray, valid: np.ndarray, reference: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One solution per target: the valid one nearest `reference` (7,) in joint space, or, with
    no reference, the one farthest from its joint limits (largest smallest margin, each joint's
    margin divided by its range).

    q: (N, S, 7), valid: (N, S). Returns (N, 7) angles (NaN where none) and found (N,) bool.
    """
    q = np.asarray(q, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    if q.ndim != 3 or q.shape[2] != params.N_JOINTS or valid.shape != q.shape[:2]:
        raise ValueError(f"expected q (N, S, 7) and valid (N, S), got {q.shape}, {valid.shape}")
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        if ref.shape != (params.N_JOINTS,):
            raise ValueError(f"reference must have shape (7,), got {ref.shape}")
        cost = np.linalg.norm(q - ref, axis=-1)
    else:
        span = params.WAM_UPPER - params.WAM_LOWER
        margin = np.minimum(q - params.WAM_LOWER, params.WAM_UPPER - q) / span
        cost = -margin.min(axis=-1)
    cost = np.where(valid, cost, np.inf)
    best = np.argmin(cost, axis=1)
    found = np.asarray(valid.any(axis=1))
    chosen = q[np.arange(len(q)), best]
    chosen[~found] = np.nan
    return chosen, found
