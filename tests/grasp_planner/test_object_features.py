"""The object features: the size of the object a hand holds and the hand's distance from its
balance point, on synthetic clouds whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_clouds import TABLE_Z, box, rod, table

from stair_grasp.grasp_planner.object_features import OBJECT_FEATURE_NAMES, object_features

TABLE = (np.array([0.0, 0.0, 1.0]), -TABLE_Z)
VOLUME, LENGTH, OFFSET = (OBJECT_FEATURE_NAMES.index(n) for n in OBJECT_FEATURE_NAMES)


def _at(x: float, y: float = 0.0, z: float = 0.01) -> np.ndarray:
    return np.array([x, y, TABLE_Z + z])


def test_a_rods_length_and_each_hands_distance_from_its_middle() -> None:
    cloud = np.r_[table(), rod((0.6, 0.0), (1.0, 0.0), 0.20, 0.01)]
    out = object_features(cloud, np.array([_at(0.6), _at(0.66), _at(0.55, 0.02)]), TABLE)
    assert out[:, LENGTH] == pytest.approx(20.0, abs=1.0)
    np.testing.assert_allclose(out[:, OFFSET], [0.0, 6.0, np.hypot(5.0, 2.0)], atol=0.6)


def test_the_volume_is_under_the_objects_top() -> None:
    """A box twice as tall has twice the volume; 10 x 6 x 4 cm is 240 cm^3, to a cell around
    its outline."""
    volumes = []
    for half_height in (0.02, 0.04):
        solid = box(
            np.array([0.6, 0.0, TABLE_Z + half_height]), np.array([0.05, 0.03, half_height])
        )
        volumes.append(object_features(np.r_[table(), solid], _at(0.6)[None], TABLE)[0, VOLUME])
    assert volumes[1] == pytest.approx(2 * volumes[0], rel=0.02)
    assert 10 * 6 * 4 <= volumes[0] <= 11 * 7 * 4 + 1e-9


def test_a_hand_high_on_a_tall_object_measures_it() -> None:
    """A box 20 cm tall, the hand centre at its top: the object is the box, not none."""
    solid = box(np.array([0.6, 0.0, TABLE_Z + 0.10]), np.array([0.03, 0.03, 0.10]))
    out = object_features(np.r_[table(), solid], _at(0.6, 0.0, 0.19)[None], TABLE)[0]
    assert out[LENGTH] == pytest.approx(6.0, abs=1.5)
    assert out[VOLUME] >= 6 * 6 * 20


def test_the_balance_point_lies_toward_the_bulk() -> None:
    """A slab 20 x 4 x 1.5 cm with a block 4 cm tall on its last 4 cm: 96 cm^3 about x = 0.58
    and 64 cm^3 about 0.68 balance at 0.62, not at the slab's middle (0.60)."""
    slab = box(np.array([0.6, 0.0, TABLE_Z + 0.0075]), np.array([0.10, 0.02, 0.0075]))
    block = box(np.array([0.68, 0.0, TABLE_Z + 0.02]), np.array([0.02, 0.02, 0.02]))
    out = object_features(np.r_[table(), slab, block], np.array([_at(0.6), _at(0.62)]), TABLE)
    np.testing.assert_allclose(out[:, OFFSET], [2.0, 0.0], atol=0.6)


def test_each_hand_measures_its_own_object_and_a_hand_far_from_all_none() -> None:
    long_rod = rod((0.5, -0.15), (1.0, 0.0), 0.24, 0.01)
    short_rod = rod((0.7, 0.15), (1.0, 0.0), 0.08, 0.01)
    centres = np.array([_at(0.5, -0.15), _at(0.7, 0.15), _at(0.6, 0.0, 0.3)])
    out = object_features(np.r_[table(), long_rod, short_rod], centres, TABLE)
    assert out[0, LENGTH] == pytest.approx(24.0, abs=1.0)
    assert out[1, LENGTH] == pytest.approx(8.0, abs=1.0)
    assert out[0, VOLUME] > 2.5 * out[1, VOLUME]
    assert out[2].tolist() == [0.0, 0.0, 0.0]


def test_a_bare_table_or_no_hands_give_zeros_of_the_right_shape() -> None:
    assert object_features(table(), _at(0.6)[None], TABLE).tolist() == [[0.0, 0.0, 0.0]]
    empty = object_features(np.zeros((0, 3)), np.zeros((0, 3)), TABLE)
    assert empty.shape == (0, len(OBJECT_FEATURE_NAMES))
