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
    """A configured SGBM matcher; `depth(left, right, focal, baseline)` for each pair."""

    def __init__(self, settings: PerceptionSettings) -> None:
        s = settings
        self.settings = s
        channels = 1
        self._sgbm = cv2.StereoSGBM_create(  # type: ignore[attr-defined]
            minDisparity=s.min_disparity,
            numDisparities=s.num_disparities,
            blockSize=s.block_size,
            P1=8 * channels * s.block_size**2,
            P2=32 * channels * s.block_size**2,
            disp12MaxDiff=s.lr_max_diff,
            uniquenessRatio=s.uniqueness_ratio,
            speckleWindowSize=s.speckle_window,
            speckleRange=s.speckle_range,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )

    def depth(
        self, left: np.ndarray, right: np.ndarray, focal: float, baseline: float
    ) -> StereoDepth:
        s = self.settings
        if left.shape[1] <= s.min_disparity + s.num_disparities:
            raise FrameError(
                f"a {left.shape[1]} pixel wide pair is too narrow for disparities up to "
                f"{s.min_disparity + s.num_disparities}"
            )
        gl, gr = _grey(left), _grey(right)
        try:
            disparity = self._sgbm.compute(gl, gr).astype(np.float32) / 16.0
        except cv2.error as exc:
            raise FrameError(f"SGBM failed on a {gl.shape[1]}x{gl.shape[0]} pair: {exc}") from exc
        gradient = np.abs(cv2.Sobel(gl, cv2.CV_32F, 1, 0, ksize=3)) / 4.0
        confidence = cv2.blur(gradient, (s.block_size, s.block_size))
        valid = (disparity >= s.min_disparity) & (confidence >= s.min_texture)
        z = np.zeros_like(disparity)
        z[valid] = focal * baseline / disparity[valid]
        z[z > s.stereo_max_depth] = 0.0
        z = drop_depth_edges(z, focal, np.radians(s.stereo_veil_angle), size=s.block_size + 2)
        return StereoDepth(z, disparity, confidence)
