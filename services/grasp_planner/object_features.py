"""Features of the whole object a grasp holds, which the local features (LOCAL_RADIUS about the
hand) cannot see: how much of it there is, how long it is, and how far the grasp is from its
balance point. A long, heavy object held far from its balance point twists out of the fingers
(docs/measurements.md, 2026-12-24 afternoon: pinches of hammers lifted only within about 6 cm
of the centre of mass).

OBJECT_FEATURE_NAMES, in order, each of the object nearest the hand centre c (the connected
component of the cloud above the table, `candidates.object_labels`, with OBJECT_GAP):
- object_volume: the volume under the object's seen top, cm^3: over a grid of OBJECT_CELL on
  the table, each cell's highest point above it times the cell's area;
- object_length: the object's extent along its principal axis in the table's plane, cm;
- balance_offset: the distance in the table's plane from c to the object's balance point (the
  centroid of that volume, uniform density assumed), cm.

A hand with no object within OBJECT_REACH of c, along the table, has all three 0.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from stair_grasp.common.voxels import cell_keys
from stair_grasp.grasp_planner.candidates import object_labels

OBJECT_FEATURE_NAMES: tuple[str, ...] = ("object_volume", "object_length", "balance_offset")
#: Cloud points at most this high above the table are the table's (m).
OBJECT_FLOOR = 0.01
#: Points closer than this in a chain are one object (m).
OBJECT_GAP = 0.015
#: The grid cell of the volume under an object's top (m).
OBJECT_CELL = 0.01
#: A hand farther than this from every object point holds none (m).
OBJECT_REACH = 0.10


def object_features(
    points: np.ndarray, centres: np.ndarray, table: tuple[np.ndarray, float]
) -> np.ndarray:
    """Features (M, len(OBJECT_FEATURE_NAMES)) of the objects nearest the hand centres (M, 3),
    of the cloud `points` (N, 3) on the `table` (grasp_geometry.table_frame)."""
    out = np.zeros((len(centres), len(OBJECT_FEATURE_NAMES)))
    normal, offset = table
    high = points[points @ normal + offset > OBJECT_FLOOR]
    if len(high) == 0 or len(centres) == 0:
        return out
    cells, heights = columns(high, normal, offset)
    tree = cKDTree(cells)
    labels = object_labels(tree, OBJECT_GAP)
    c = centres - np.outer(centres @ normal + offset, normal)  # on the table, as the cells
    distance, nearest = tree.query(c, k=1)
    held = (distance <= OBJECT_REACH) & (labels[nearest] >= 0)
    for label in np.unique(labels[nearest[held]]):
        own = labels == label
        foot, h = cells[own], heights[own]
        balance = balance_point(foot, h)
        _, _, vt = np.linalg.svd(foot - balance, full_matrices=False)
        axis = vt[0] - (vt[0] @ normal) * normal
        axis /= np.linalg.norm(axis)
        rows = held & (labels[nearest] == label)
        out[rows, 0] = h.sum() * OBJECT_CELL**2 * 1e6
        out[rows, 1] = np.ptp(foot @ axis) * 100.0
        out[rows, 2] = np.linalg.norm(c[rows] - balance, axis=1) * 100.0
    return out


def balance_point(cells: np.ndarray, tops: np.ndarray) -> np.ndarray:
    """The balance point, on the table, of one object's `columns`: the centroid of the volume
    under its seen top, uniform density assumed."""
    return np.asarray(np.average(cells, axis=0, weights=tops))


def columns(high: np.ndarray, normal: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """The centres (K, 3) on the table of the grid cells under the points `high`, and each
    cell's highest point above the table (K,)."""
    height = high @ normal + offset
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    index = np.floor(np.column_stack([high @ u, high @ v]) / OBJECT_CELL)
    keys = cell_keys(index.astype(np.int64))
    _, first, cell = np.unique(keys, return_index=True, return_inverse=True)
    top = np.full(len(first), -np.inf)
    np.maximum.at(top, cell.reshape(-1), height)
    a, b = ((index[first] + 0.5) * OBJECT_CELL).T
    return -offset * normal + np.outer(a, u) + np.outer(b, v), top
