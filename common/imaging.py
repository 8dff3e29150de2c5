"""Images the services derive from sensor frames, computed one way wherever they are needed."""

from __future__ import annotations

import numpy as np


def amplitude_image(amplitude: np.ndarray | None, depth: np.ndarray) -> np.ndarray:
    """The 8-bit intensity image of a ToF frame: its amplitude (H, W) with the 99th percentile at
    255, or its depth (H, W) where the frame has no amplitude. Perception publishes this image and
    the 2-D grasp-point classifier is trained on it, so both must compute it here."""
    source = amplitude if amplitude is not None else depth
    top = float(np.percentile(source, 99)) if source.size else 0.0
    if top <= 0:
        return np.zeros(source.shape, np.uint8)
    image: np.ndarray = np.clip(source / top * 255.0, 0, 255).astype(np.uint8)
    return image
