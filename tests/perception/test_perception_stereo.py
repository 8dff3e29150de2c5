"""SGBM depth on synthetic rectified pairs with a known disparity."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stair_grasp.common.imaging import amplitude_image
from stair_grasp.perception.errors import FrameError, SettingsError
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.perception.stereo import StereoMatcher

FOCAL, BASELINE = 500.0, 0.12


def _texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    noise = np.random.default_rng(seed).uniform(0, 255, (h, w)).astype(np.float32)
    return cv2.GaussianBlur(noise, (0, 0), 1.5).clip(0, 255).astype(np.uint8)


def _pair(left: np.ndarray, disparity: int) -> tuple[np.ndarray, np.ndarray]:
    """The right image of a fronto-parallel plane: every pixel `disparity` columns to the left."""
    right = np.zeros_like(left)
    right[:, :-disparity] = left[:, disparity:]
    return left, right


def test_a_textured_plane_comes_out_at_f_b_over_d() -> None:
    left, right = _pair(_texture(120, 320), 40)
    out = StereoMatcher(PerceptionSettings()).depth(left, right, FOCAL, BASELINE)
    valid = out.depth > 0
    assert (out.disparity[:, 160:300] >= 16).mean() > 0.95  # SGBM matched nearly everything
    assert valid[:, 160:300].mean() > 0.7  # and the confident part of it is kept
    error = np.abs(out.depth[valid] / (FOCAL * BASELINE / 40) - 1.0)
    assert np.median(error) < 0.002 and np.percentile(error, 99) < 0.02
    assert out.confidence.shape == left.shape


def test_a_textureless_surface_is_a_hole() -> None:
    flat = np.full((120, 320), 128, np.uint8)
    noise = np.random.default_rng(1).normal(0, 1.0, flat.shape)  # sensor noise only
    left = np.clip(flat + noise, 0, 255).astype(np.uint8)
    right = np.clip(flat + noise[:, ::-1], 0, 255).astype(np.uint8)
    out = StereoMatcher(PerceptionSettings()).depth(left, right, FOCAL, BASELINE)
    assert (out.depth > 0).mean() < 0.01


def test_rgb_pairs_match_like_grey_ones() -> None:
    left, right = _pair(_texture(120, 320, seed=2), 48)
    rgb = StereoMatcher(PerceptionSettings()).depth(
        np.dstack([left] * 3), np.dstack([right] * 3), FOCAL, BASELINE
    )
    assert np.median(rgb.depth[rgb.depth > 0]) == np.float32(FOCAL * BASELINE / 48)


def test_amplitude_image_scales_to_8_bits() -> None:
    amp = np.linspace(0, 1, 100, dtype=np.float32).reshape(10, 10)
    img = amplitude_image(amp, amp)
    assert img.dtype == np.uint8 and img.max() == 255 and img.min() == 0
    assert np.all(amplitude_image(np.zeros((4, 4), np.float32), np.zeros((4, 4))) == 0)


def test_a_pair_too_small_to_match_is_a_frame_error() -> None:
    matcher = StereoMatcher(PerceptionSettings())
    for shape in ((8, 8), (480, 64)):
        with pytest.raises(FrameError):
            matcher.depth(np.zeros(shape, np.uint8), np.zeros(shape, np.uint8), FOCAL, BASELINE)


def test_matching_a_shrunk_pair_gives_full_resolution_depth() -> None:
    left, right = _pair(_texture(240, 640, seed=3), 48)
    settings = PerceptionSettings(stereo_downsample=2)
    out = StereoMatcher(settings).depth(left, right, FOCAL, BASELINE)
    assert out.depth.shape == out.disparity.shape == left.shape
    valid = out.depth > 0
    assert valid[:, 300:600].mean() > 0.7
    error = np.abs(out.depth[valid] / (FOCAL * BASELINE / 48) - 1.0)
    assert np.median(error) < 0.005 and np.percentile(error, 99) < 0.03
    with pytest.raises(SettingsError):
        PerceptionSettings(stereo_downsample=3)  # 64 disparities are not 3 x 16 n
