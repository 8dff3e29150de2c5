"""Pinch candidates: top-down grasps of thin objects lying flat, whose palm moves on while the
fingers close.

A held palm cannot close on an object lower than its fingertips can meet at: the fingertips
sweep up and in as they close, so over a marker lying flat they meet above it (docs/
measurements.md, 2026-12-24 morning: 6 of 3025 held candidates lifted markers). A pinch places
the open fingertips `clearance` above the table and moves the palm on along its approach by
`descent` while the fingers close, so the tips slide in along the table and under the object's
sides, as a person picks a pen off a desk (a surface-constrained grasp).

Each low object gets candidates at `stations` points along its principal axis about its balance
point (`pinch_centre`), each closing across the axis and at `tilts` from it. The objects are the
connected components (`candidates.object_labels`) of the cloud higher than `floor` above the
table: lower, the sensors' noise around an object joins it to the table's. A low object lies
flat: no part of it is higher than `max_top` above the table (a hammer's head is; a pinch at its
handle, the head hanging from the fingertips, lifted 5 of 48 hammers where held grasps lifted
20). A station is kept where the object is narrow: its strip across the axis there (1 cm wide)
at most `max_width` across, e.g. a spatula's handle but not its blade. Pinches are grasps of
their own kind (`descent` > 0 in the grasp JSON, version 2), scored by a model trained on pinch
lift tests (`train --primitive pinch`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from stair_grasp.common.robot import params as robot
from stair_grasp.common.voxels import voxel_keys
from stair_grasp.grasp_planner.candidates import object_labels
from stair_grasp.grasp_planner.hand_model import OCTREE_RESOLUTION, fingertip_reach, hand_corners
from stair_grasp.grasp_planner.object_features import columns
from stair_grasp.grasp_planner.settings import PinchParams

#: Fewest voxels of an object that gets pinch candidates; fewer are a speck or a sliver.
_MIN_VOXELS = 10
#: An object whose top is lower than this above the table (m) is the table's noise (the fused
#: cloud's table points reach 1 cm above its plane).
_MIN_TOP = 0.012
#: A station's axis is that of the object's voxels within this distance of it (m).
_STATION_RADIUS = 0.03
#: Along the axis, a station's footprint is the object's voxels within this distance (m).
_STATION_HALF_WIDTH = 0.01


def pinch_poses(
    voxels: np.ndarray, plane: np.ndarray, gap: float, params: PinchParams
) -> np.ndarray:
    """Palm poses (M, 4, 4) of pinch candidates on the low objects among the voxel means (V, 3)
    of the cloud; plane (a, b, c, d); points closer than `gap` in a chain are one object."""
    normal, offset = np.asarray(plane[:3], float), float(plane[3])
    voxels = voxels[voxels @ normal + offset > params.floor]
    labels = object_labels(cKDTree(voxels), gap)
    lift = fingertip_reach(params.preshape) + params.clearance
    poses = []
    for label in np.unique(labels[labels >= 0]):
        own = voxels[labels == label]
        height = own @ normal + offset
        if len(own) < _MIN_VOXELS or not _MIN_TOP <= height.max() <= params.max_top:
            continue  # a speck, or not lying flat: a tall part is for a held grasp
        foot = own - height[:, None] * normal  # the object's voxels dropped onto the table
        balance = pinch_centre(*columns(own, normal, offset))
        for centre, axis in _stations(foot, balance, normal, gap, params):
            for tilt in params.tilts:
                poses.append(_palm(centre + lift * normal, axis, normal, tilt))
    return np.array(poses).reshape(-1, 4, 4)


def pinch_centre(cells: np.ndarray, tops: np.ndarray) -> np.ndarray:
    """Where an object's pinch stations centre, on the table: the centroid of its `columns`, each
    weighed by its seen top's height squared, not by its height (the volume under it, as
    `object_features.balance_point` weighs it).

    Under a low top there is often air: a spatula's blade, 3 mm thick, hovers at its handle's
    half height, so the volume under its top counts it about three times over and puts the
    balance point about 1 cm toward the blade, where a pinch, which resists little torque,
    drops it (docs/measurements.md, 2026-12-24 late evening: 203 of 248 pinches on the handle's
    side of the true centre of mass lifted, 27 of 87 on the blade's). Weighing by height once
    more discounts the low parts, where such overhangs are. Where the top is equally high all
    along the object, or mirrored about its middle (a marker, a ring), the point is the same."""
    return np.asarray(np.average(cells, axis=0, weights=tops**2))


def near_pinches(points: np.ndarray, poses: np.ndarray, params: PinchParams) -> np.ndarray:
    """Mask (N,) of the `points` that the open hand of a pinch at one of `poses` (M, 4, 4), or
    on its way in, might touch: those in the box that holds every palm origin padded by the
    hand's reach (its farthest box corner, its approach and its descent). A pinch's hand checker
    needs no others."""
    if len(poses) == 0:
        return np.zeros(len(points), bool)
    corners = hand_corners(0.0, params.preshape)
    reach = np.linalg.norm(corners, axis=1).max() + robot.APPROACH_DISTANCE + params.descent
    origins = poses[:, :3, 3]
    low, high = origins.min(axis=0) - reach, origins.max(axis=0) + reach
    return np.asarray(np.all((points >= low) & (points <= high), axis=1))


def standing_cloud(
    points: np.ndarray,
    plane: np.ndarray,
    floor: float,
    tolerance: float,
    resolution: float = OCTREE_RESOLUTION,
) -> np.ndarray:
    """The cloud a pinch's hand is checked against: the points higher than `floor` above the
    table (lower ones are the sensors' noise, which the fingertips slide through), and copies
    of them dropped to between `tolerance` and `floor` above it, the objects' sides standing on
    the table where the noise hides them. The dropped points are first thinned to one per
    `resolution` voxel (a column of points drops onto one spot; the hand checker's octree
    would keep one per cell anyway)."""
    normal, offset = np.asarray(plane[:3], float), float(plane[3])
    height = points @ normal + offset
    high = points[height > floor]
    drop = high - (height[height > floor, None] * normal)
    if len(drop):
        drop = drop[np.unique(voxel_keys(drop, resolution), return_index=True)[1]]
    copies = [drop + h * normal for h in np.linspace(tolerance, floor, 4)[1:-1]]
    return np.concatenate([high, *copies])


def _stations(
    foot: np.ndarray, balance: np.ndarray, normal: np.ndarray, gap: float, params: PinchParams
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Points on the table, with the object's axis there, where the fingers close across an
    object whose voxels dropped onto the table are `foot` (V, 3) and whose balance point is
    `balance` (pinch_centre).

    A pinch holds the object at its fingertips and resists little torque, so the stations sit
    about the balance point, every `station_spacing` either side of it along the object's
    principal axis, `stations` in all, within the object. At each, the object's axis is that
    of its part within _STATION_RADIUS (a bent object turns), and the station moves to the
    middle of the object's part that the strip across that axis (_STATION_HALF_WIDTH wide)
    crosses there (the strip's voxels no farther than `gap` apart: a ring's near side, not
    its far one), if that part is narrow enough (max_width)."""
    axis = _axis(foot, normal)
    along = (foot - balance) @ axis
    offsets = (np.arange(params.stations) - (params.stations - 1) / 2) * params.station_spacing
    out = []
    for t in np.unique(np.clip(offsets, along.min(), along.max())):
        point = balance + t * axis
        near = np.linalg.norm(foot - point, axis=1) <= _STATION_RADIUS
        if near.sum() < _MIN_VOXELS // 2:
            continue
        local = _axis(foot[near], normal)
        across = np.cross(normal, local)
        centre = foot[near].mean(axis=0)
        part = np.abs((foot - centre) @ local) <= _STATION_HALF_WIDTH  # a strip across it
        side = _run_about_zero(np.sort((foot[part] - centre) @ across), gap)
        if len(side) == 0 or side[-1] - side[0] > params.max_width:
            continue
        out.append((centre + (side[-1] + side[0]) / 2 * across, local))
    return out


def _run_about_zero(values: np.ndarray, gap: float) -> np.ndarray:
    """Of sorted `values`, the run (no two neighbours farther than `gap` apart) that holds 0 or,
    if none does, the one nearest it; empty if there are no values."""
    if len(values) == 0:
        return values
    runs = np.split(values, np.flatnonzero(np.diff(values) > gap) + 1)
    return min(runs, key=lambda r: max(r[0], -r[-1], 0.0))


def _axis(foot: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The unit principal axis of points on the table, in the table's plane."""
    _, _, vt = np.linalg.svd(foot - foot.mean(axis=0), full_matrices=False)
    axis = vt[0] - (vt[0] @ normal) * normal
    return np.asarray(axis / np.linalg.norm(axis))


def _palm(position: np.ndarray, axis: np.ndarray, normal: np.ndarray, tilt: float) -> np.ndarray:
    """The palm pose at `position`, approaching against `normal` (down onto the table), its
    closing axis (y) across `axis` turned by `tilt` radians about the approach."""
    z = -normal
    closing = np.cross(normal, axis)
    y = np.cos(tilt) * closing + np.sin(tilt) * axis
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = np.cross(y, z), y, z, position
    return T
