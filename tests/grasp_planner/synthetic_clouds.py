"""Shared by the planner's tests: clouds of a table top and boxes standing on it, as a fused
cloud sees them (surfaces on a grid, no face resting on the table)."""

from __future__ import annotations

import numpy as np

TABLE_Z = -0.10
BOX_CENTRE, BOX_HALF = np.array([0.6, 0.0, TABLE_Z + 0.05]), np.array([0.03, 0.03, 0.05])


def table(x: tuple[float, float] = (0.3, 1.0), step: float = 0.006) -> np.ndarray:
    """The table top at TABLE_Z, x in `x`, |y| < 0.4, on a grid of `step`."""
    gx, gy = np.meshgrid(np.arange(*x, step), np.arange(-0.4, 0.4, step))
    return np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, TABLE_Z)]


def box(centre: np.ndarray, half: np.ndarray, step: float = 0.005) -> np.ndarray:
    """The surface of an axis-aligned box, without its bottom face."""
    faces = []
    for axis in range(3):
        u, v = (a for a in range(3) if a != axis)
        gu, gv = np.meshgrid(*(np.arange(-half[a], half[a] + 1e-9, step) for a in (u, v)))
        for sign in (-1, 1) if axis != 2 else (1,):
            f = np.zeros((gu.size, 3))
            f[:, u], f[:, v], f[:, axis] = gu.ravel(), gv.ravel(), sign * half[axis]
            faces.append(f)
    return np.concatenate(faces) + np.asarray(centre)


def box_on_table(x: float = 0.6) -> np.ndarray:
    """The table with a 6 x 6 x 10 cm box standing on it at (x, 0)."""
    return np.r_[table(), box(np.array([x, 0.0, BOX_CENTRE[2]]), BOX_HALF)]


def rod(centre: tuple[float, float], direction: tuple[float, float], length: float = 0.14,
         radius: float = 0.008) -> np.ndarray:  # fmt: skip
    """The upper half of a cylinder lying on the table, as cameras above see it."""
    d = np.array([*direction, 0.0]) / np.linalg.norm(direction)
    across = np.cross([0.0, 0.0, 1.0], d)
    t, a = np.meshgrid(np.arange(-length / 2, length / 2, 0.004), np.linspace(0, np.pi, 9))
    t, a = t.ravel(), a.ravel()
    return (
        np.array([*centre, TABLE_Z + radius])
        + t[:, None] * d
        + (radius * np.cos(a))[:, None] * across
        + (radius * np.sin(a))[:, None] * np.array([0.0, 0.0, 1.0])
    )
