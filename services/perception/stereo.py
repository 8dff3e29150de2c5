"""Depth from a rectified stereo pair with OpenCV's semi-global matcher (SGBM).

SGBM itself does the left-right consistency check (`disp12MaxDiff`), the uniqueness test and
speckle filtering (`speckleWindowSize`, `speckleRange`). The confidence of a disparity is the
texture under its matching block (mean horizontal grey-level gradient): regions without texture,
like a plain tabletop or a bowl's surface, get low confidence and are dropped, so they come out
as holes, as in the paper's Figure 3. Pixels within a block of a depth edge are dropped too: block
matching smears the nearer surface across the edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stair_grasp.perception.errors import FrameError
from stair_grasp.perception.geometry import drop_depth_edges
from stair_grasp.perception.settings import PerceptionSettings


@dataclass(frozen=True)
class StereoDepth:
    """Z-depth (H, W) float32 in the left camera (0 where missing) and its confidence (H, W)."""

    depth: np.ndarray
    disparity: np.ndarray
    confidence: np.ndarray


def _grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


class StereoMatcher:
    """A configured SGBM matcher; `depth(left, right, focal, baseline)` for each pair.

    With `stereo_downsample` k > 1 SGBM matches the pair shrunk k times (about k^3 less work:
    k^2 pixels, k times fewer disparities) and its disparities are scaled back to full
    resolution; the texture test and depth edges stay at full resolution.
    """

    def __init__(self, settings: PerceptionSettings) -> None:
        s = settings
        self.settings = s
        k = self.scale = s.stereo_downsample
        block = s.block_size
        self._sgbm = cv2.StereoSGBM_create(  # type: ignore[attr-defined]
            minDisparity=s.min_disparity // k,
            numDisparities=s.num_disparities // k,
            blockSize=block,
            P1=8 * block**2,  # one grey channel
            P2=32 * block**2,
            disp12MaxDiff=s.lr_max_diff,
            uniquenessRatio=s.uniqueness_ratio,
            speckleWindowSize=s.speckle_window // k**2,
            speckleRange=s.speckle_range,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )

    def depth(
        self, left: np.ndarray, right: np.ndarray, focal: float, baseline: float
    ) -> StereoDepth:
        s, k = self.settings, self.scale
        if left.shape[1] <= s.min_disparity + s.num_disparities:
            raise FrameError(
                f"a {left.shape[1]} pixel wide pair is too narrow for disparities up to "
                f"{s.min_disparity + s.num_disparities}"
            )
        gl, gr = _grey(left), _grey(right)
        try:
            disparity = self._disparity(gl, gr)
        except cv2.error as exc:
            raise FrameError(f"SGBM failed on a {gl.shape[1]}x{gl.shape[0]} pair: {exc}") from exc
        gradient = np.abs(cv2.Sobel(gl, cv2.CV_32F, 1, 0, ksize=3)) / 4.0
        confidence = cv2.blur(gradient, (s.block_size * k, s.block_size * k))
        valid = (disparity >= s.min_disparity) & (confidence >= s.min_texture)
        z = np.zeros_like(disparity)
        z[valid] = focal * baseline / disparity[valid]
        z[z > s.stereo_max_depth] = 0.0
        angle = np.radians(s.stereo_veil_angle)
        z = drop_depth_edges(z, focal, angle, size=s.block_size * k + 2)
        return StereoDepth(z, disparity, confidence)

    def _disparity(self, gl: np.ndarray, gr: np.ndarray) -> np.ndarray:
        """Full-resolution disparities (float32 pixels; below min_disparity where none)."""
        k = self.scale
        if k == 1:
            disparity: np.ndarray = self._sgbm.compute(gl, gr).astype(np.float32) / 16.0
            return disparity
        h, w = gl.shape
        small = (w // k, h // k)
        shrunk = [cv2.resize(g, small, interpolation=cv2.INTER_AREA) for g in (gl, gr)]
        coarse = self._sgbm.compute(*shrunk).astype(np.float32) * (k / 16.0)
        # bilinear: a slanted surface stays smooth, not k x k steps; pixels next to a coarse
        # pixel without a disparity get none
        matched = (coarse >= self.settings.min_disparity).astype(np.float32)
        full = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)
        whole = cv2.resize(matched, (w, h), interpolation=cv2.INTER_LINEAR) >= 1.0
        return np.where(whole, full, np.float32(-1.0))
