"""Features beyond the paper's 19: where the hand is, and the shape of what lies between the
fingers.

The paper's conclusion asks for more features. The 19 describe the local cloud around a hand but
not the hand itself, nor the table, nor where in the closing hand the object sits. Within one scene
(where selection happens) those are what separate a grasp that holds from one whose fingertips
press on the table or close on the object's rim. All are computed for M candidates at once, from
the (candidate, voxel centroid) pairs of the local regions that `features` already builds.

GEOMETRY_FEATURE_NAMES, in order (palm frame of conventions.md: h = +y, v = +x, approach +z;
lengths in metres):
- spread, preshape: the hand's configuration (radians);
- approach_down: the approach direction's component along the table's downward normal (1: straight
  down onto the table, 0: parallel to it, -1: up from below);
- palm_height: the palm origin's height above the table plane;
- tip_clearance: the height above the table of the farthest point out along the approach that the
  closing fingertips pass (palm_height - reach * approach_down);
- palm_front: the visible surface (cm^2, as the paper's contact features) within PALM_FRONT_DEPTH
  in front of the palm's face: what the palm would push before the fingers close;
- grasp_offset_h, grasp_offset_v: |weighted mean| of the grasp region's points along h and v: how
  far off the hand's axis the object sits (an off-centre object is pushed by the first finger);
- grasp_width_h, grasp_width_v: the weighted standard deviation of those points along h and v;
- grasp_depth: their weighted mean distance out from the palm along the approach;
- grasp_near, grasp_far: the nearest and farthest of them along the approach;
- grasp_balance: |1/2 - the share of their weight on F3's side (+h)|: how evenly the fingers of
  the two sides meet the object;
- grasp_top: the height above the table of the highest of them.
An empty grasp region gives 0 for every grasp_* feature (grasp_balance too: no finger meets
anything, so none meets more than another).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from stair_grasp.common.robot import params

#: How far in front of the palm's face palm_front looks (m).
PALM_FRONT_DEPTH = 0.025

GEOMETRY_FEATURE_NAMES: tuple[str, ...] = (
    "spread",
    "preshape",
    "approach_down",
    "palm_height",
    "tip_clearance",
    "palm_front",
    "grasp_offset_h",
    "grasp_offset_v",
    "grasp_width_h",
    "grasp_width_v",
    "grasp_depth",
    "grasp_near",
    "grasp_far",
    "grasp_balance",
    "grasp_top",
)


def table_frame(plane: ArrayLike | None, points: np.ndarray) -> tuple[np.ndarray, float]:
    """The table plane (a, b, c, d) as its unit upward normal n and offset (height = n.p + offset).

    Upward is toward +z of `base`. Without a plane (None: the planner found no table), the
    level plane through the cloud's lowest point stands in. ValueError if the plane is not 4
    finite numbers.
    """
    if plane is None:
        return np.array([0.0, 0.0, 1.0]), -float(points[:, 2].min()) if len(points) else 0.0
    p = np.asarray(plane, dtype=float).reshape(-1)
    if p.shape != (4,) or not np.all(np.isfinite(p)) or np.linalg.norm(p[:3]) == 0.0:
        raise ValueError(f"the table plane must be 4 finite numbers (a, b, c, d), got {plane!r}")
    scale = np.linalg.norm(p[:3]) * (1.0 if p[2] >= 0.0 else -1.0)
    return p[:3] / scale, float(p[3] / scale)


def geometry_features(
    poses: np.ndarray,
    spreads: np.ndarray,
    preshapes: np.ndarray,
    reaches: np.ndarray,
    table: tuple[np.ndarray, float],
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    heights: np.ndarray,
    area_per_point: float,
) -> np.ndarray:
    """Features (M, len(GEOMETRY_FEATURE_NAMES)) of M candidates.

    poses (M, 4, 4) in `base`; spreads, preshapes and the fingertips' reaches (M,); the table
    (`table_frame`); pairs: per (candidate, centroid) pair, grouped by candidate, the
    candidate's index, the centroid's index, its offset in that palm frame (P, 3), its weight
    (points) and whether it lies in the grasp region; heights: each centroid's above the table;
    area_per_point in cm^2.
    """
    cand, centroid, loc, weight, grasp = pairs
    m = len(poses)
    normal, offset = table
    out = np.zeros((m, len(GEOMETRY_FEATURE_NAMES)))
    out[:, 0], out[:, 1] = spreads, preshapes
    down = -(poses[:, :3, 2] @ normal)
    out[:, 2] = down
    out[:, 3] = poses[:, :3, 3] @ normal + offset
    out[:, 4] = out[:, 3] - reaches * down
    ahead = np.flatnonzero((loc[:, 2] > 0.0) & (loc[:, 2] <= PALM_FRONT_DEPTH))
    on_palm = np.abs(loc[ahead, :2]) <= (params.PALM_HALF_X, params.PALM_HALF_Y)
    front = ahead[on_palm.all(axis=1)]
    out[:, 5] = area_per_point * np.bincount(cand[front], weight[front], minlength=m)

    g = np.flatnonzero(grasp)
    gc, gw = cand[g], weight[g]
    x, y, z = loc[g].T
    total = np.bincount(gc, gw, minlength=m)
    some = total > 0.0

    def mean(q: np.ndarray) -> np.ndarray:
        return np.divide(np.bincount(gc, gw * q, minlength=m), total, np.zeros(m), where=some)

    mx, my, mz = mean(x), mean(y), mean(z)
    out[:, 6], out[:, 7] = np.abs(my), np.abs(mx)
    out[:, 8] = np.sqrt(np.maximum(mean(y**2) - my**2, 0.0))
    out[:, 9] = np.sqrt(np.maximum(mean(x**2) - mx**2, 0.0))
    out[:, 10] = mz
    out[:, 11] = _extreme(np.minimum, gc, z, m)
    out[:, 12] = _extreme(np.maximum, gc, z, m)
    f3_side = np.bincount(gc[y > 0.0], gw[y > 0.0], minlength=m)
    out[:, 13] = np.abs(0.5 - np.divide(f3_side, total, np.full(m, 0.5), where=some))
    out[:, 14] = _extreme(np.maximum, gc, heights[centroid[g]], m)
    return out


def _extreme(ufunc: np.ufunc, index: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """Per candidate, ufunc.reduce (np.minimum or np.maximum) of its values; 0 where it has none.

    index (sorted: the pairs come grouped by candidate) names each value's candidate.
    """
    out = np.zeros(m)
    if len(index):
        starts = np.flatnonzero(np.r_[True, index[1:] != index[:-1]])
        out[index[starts]] = ufunc.reduceat(values, starts)
    return out
