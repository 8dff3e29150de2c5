"""Pinch candidates: where they are made, how they stand, and what their hand is checked against."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_clouds import TABLE_Z, box, rod, table

from stair_grasp.common.voxels import voxel_means
from stair_grasp.grasp_planner import pinch
from stair_grasp.grasp_planner.hand_model import fingertip_reach
from stair_grasp.grasp_planner.object_features import balance_point
from stair_grasp.grasp_planner.settings import PinchParams, SettingsError

PLANE = np.array([0.0, 0.0, 1.0, -TABLE_Z])
PARAMS = PinchParams()
GAP = 0.015


def _poses(points: np.ndarray, params: PinchParams = PARAMS) -> np.ndarray:
    voxels, _ = voxel_means(points, GAP / 2)
    return pinch.pinch_poses(voxels.reshape(-1, 3), PLANE, GAP, params)


def test_a_rod_lying_flat_gets_top_down_pinches_closing_across_it() -> None:
    poses = _poses(np.r_[table(), rod((0.6, 0.05), (1.0, 1.0))])
    assert len(poses) == PARAMS.stations * len(PARAMS.tilts)
    approach, closing = poses[:, :3, 2], poses[:, :3, 1]
    np.testing.assert_allclose(approach, np.tile([0.0, 0.0, -1.0], (len(poses), 1)), atol=1e-9)
    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    untilted = np.abs(closing @ axis) < 0.05  # tilt 0: across the rod
    assert untilted.sum() == PARAMS.stations
    # the open fingertips `clearance` above the table, every station on the rod's axis
    tips = poses[:, 2, 3] - fingertip_reach(PARAMS.preshape)
    np.testing.assert_allclose(tips, TABLE_Z + PARAMS.clearance, atol=1e-9)
    offset = poses[:, :2, 3] - [0.6, 0.05]
    off_axis = offset[:, 0] * axis[1] - offset[:, 1] * axis[0]
    assert np.abs(off_axis).max() < 0.006
    for R in poses[:, :3, :3]:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_the_stations_stand_about_the_balance_point_toward_the_bulkier_end() -> None:
    """A thin rod (20 cm) alone, and ending in a thick one (6 cm): with the thick end the
    volume, and the balance point, lie toward it, and so do the stations."""
    thin = rod((0.60, 0.0), (1.0, 0.0), 0.20, 0.008)
    thick = rod((0.73, 0.0), (1.0, 0.0), 0.06, 0.015)
    alone, bulky = (
        np.sort(_poses(np.r_[table(), *rods], PinchParams(tilts=(0.0,)))[:, 0, 3])
        for rods in ((thin,), (thin, thick))
    )
    assert len(alone) == len(bulky) == PARAMS.stations
    assert alone[1] == pytest.approx(0.60, abs=0.01)
    assert bulky[1] > alone[1] + 0.05
    assert np.all(np.abs(np.diff(alone) - PARAMS.station_spacing) < 0.006)


def test_the_stations_centre_toward_the_thick_part_of_an_object_with_a_low_overhang() -> None:
    """A spatula's columns: a handle 2 cm high (x 0-10 cm), a blade's top 1 cm high (10-20 cm).
    The volume under the tops centres at 8.3 cm; weighed by height once more, toward the
    handle (7.0 cm). Where the top is level, both are the middle."""
    x = np.arange(0.005, 0.2, 0.01)
    cells = np.c_[x, np.zeros_like(x), np.zeros_like(x)]
    tops = np.where(x < 0.1, 0.02, 0.01)
    uniform = balance_point(cells, tops)
    assert uniform[0] == pytest.approx(0.0833, abs=1e-3)
    assert pinch.pinch_centre(cells, tops)[0] == pytest.approx(0.070, abs=1e-3)
    np.testing.assert_allclose(pinch.pinch_centre(cells, np.full_like(x, 0.01)), [0.1, 0, 0])


def test_a_ring_is_pinched_across_its_near_side_not_across_the_hole() -> None:
    """A ring (5 cm about its centre, a 1.2 cm tube) lying flat: the strip across it crosses
    both sides and the hole, 12 cm in all; each station closes across one side's tube."""
    around, a = np.meshgrid(np.linspace(0, 2 * np.pi, 80, endpoint=False), np.linspace(0, np.pi, 9))
    radial = 0.05 + 0.012 * np.cos(a.ravel())
    ring = np.c_[
        0.6 + radial * np.cos(around.ravel()),
        radial * np.sin(around.ravel()),
        TABLE_Z + 0.012 + 0.012 * np.sin(a.ravel()),
    ]
    poses = _poses(np.r_[table(), ring], PinchParams(tilts=(0.0,)))
    assert len(poses) >= 2
    for T in poses:
        out = T[:2, 3] - [0.6, 0.0]
        assert np.linalg.norm(out) == pytest.approx(0.05, abs=0.01)  # on the tube
        assert abs(T[:2, 1] @ out / np.linalg.norm(out)) > 0.9  # closing across it


def test_tall_wide_and_no_objects_get_none() -> None:
    tall = box(np.array([0.6, 0.0, TABLE_Z + 0.05]), np.array([0.01, 0.06, 0.05]))
    wide = box(np.array([0.6, 0.0, TABLE_Z + 0.01]), np.array([0.08, 0.08, 0.01]))
    assert len(_poses(np.r_[table(), tall])) == 0
    assert len(_poses(np.r_[table(), wide])) == 0
    noisy = table() + np.r_[0.0, 0.0, 0.0] + np.random.default_rng(0).normal(0, 0.003, (1, 3))
    assert len(_poses(noisy)) == 0


def test_a_bent_object_is_pinched_across_its_own_part_at_each_station() -> None:
    """An L of two rods: each station closes across the rod it stands on, not the L's axis."""
    ell = np.r_[rod((0.60, 0.0), (1.0, 0.0), 0.12), rod((0.66, 0.06), (0.0, 1.0), 0.12)]
    poses = _poses(np.r_[table(), ell], PinchParams(tilts=(0.0,), stations=4))
    assert len(poses) >= 2
    for T in poses:
        on_first = abs(T[1, 3]) < 0.012 and T[0, 3] < 0.65
        on_second = abs(T[0, 3] - 0.66) < 0.012 and T[1, 3] > 0.01
        assert on_first or on_second
        rod_axis = np.array([1.0, 0.0, 0.0]) if on_first else np.array([0.0, 1.0, 0.0])
        assert abs(T[:3, 1] @ rod_axis) < 0.3  # closing across that rod


def test_the_standing_cloud_drops_the_table_noise_and_stands_the_objects_on_the_table() -> None:
    lying = rod((0.6, 0.0), (1.0, 0.0))
    noise = np.c_[np.full(5, 0.5), np.zeros(5), np.full(5, TABLE_Z + 0.007)]
    cloud = pinch.standing_cloud(np.r_[lying, noise], PLANE, PARAMS.floor, 0.004)
    height = cloud[:, 2] - TABLE_Z
    assert not np.any(np.isclose(cloud[:, 0], 0.5) & (height < PARAMS.floor))  # noise gone
    high = lying[lying[:, 2] - TABLE_Z > PARAMS.floor]
    low = cloud[height < PARAMS.floor]
    assert low[:, 2].min() - TABLE_Z > 0.004  # above the tolerance: obstacles to the hand
    # every high point, and under each, within a voxel, a copy at each of two lower heights
    assert len(cloud) < 3 * len(high) and np.array_equal(cloud[: len(high)], high)
    assert len(np.unique(np.round(low[:, 2], 6))) == 2
    for z in np.unique(np.round(low[:, 2], 6)):
        layer = low[np.isclose(low[:, 2], z)]
        gaps = np.linalg.norm(high[:, None, :2] - layer[None, :, :2], axis=2).min(axis=1)
        assert gaps.max() < 0.005 * np.sqrt(2)


def test_a_pinch_hand_is_checked_against_the_points_within_its_reach() -> None:
    """A marker here, a box 1 m away: the box's points are out of reach of the pinches' hands
    and need no checking; the marker's and the table's about it are kept."""
    lying = rod((0.6, 0.0), (1.0, 0.0))
    far = box(np.array([1.6, 0.0, TABLE_Z + 0.05]), np.array([0.03, 0.03, 0.05]))
    cloud = np.r_[table(), lying, far]
    poses = _poses(cloud)
    near = pinch.near_pinches(cloud, poses, PARAMS)
    assert near[len(table()) : len(table()) + len(lying)].all()
    assert not near[-len(far) :].any()
    reach = np.linalg.norm(cloud[:, :2] - poses[:, None, :2, 3], axis=2).min(axis=0)
    assert np.all(near[reach < 0.2])
    assert not pinch.near_pinches(cloud, np.zeros((0, 4, 4)), PARAMS).any()


def test_pinch_settings_are_checked() -> None:
    with pytest.raises(SettingsError):
        PinchParams(descent=0.0)
    with pytest.raises(SettingsError):
        PinchParams(preshape=3.0)
    with pytest.raises(SettingsError):
        PinchParams(tilts=())
    with pytest.raises(SettingsError):
        PinchParams(station_spacing=0.0)
