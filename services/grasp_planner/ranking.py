"""Stage 7: the order in which the planner offers its grasps.

The classifier finds the good grasps but orders its best ones poorly: among its five best in a
scene, how well a grasp scores says little about which of them holds (in clutter, it put 51 % of
a capture's pairs of a lifting and a missing grasp in the right order). How deep the object sits
in the closing hand says more: an object held near the palm is wrapped by the fingers' whole
length, one held at the fingertips is pinched and slips. So the classifier's `deep_first` best
come first in the order of their `grasp_depth` (grasp_geometry: the mean distance of the points
between the fingers from the palm), the shallowest first; the rest follow by score. A grasp with
nothing between its fingers (grasp_depth 0) is not deep: it keeps its place behind them.
Measured in docs/measurements.md (2026-12-24): the lab eval's first choices lifted 3 (single
objects) and 8 (clutter) points more often.

Where a scene offers a choice, the held grasps of standing objects come first, before every
grasp of an object lying flat (held or pinched): a held palm closes on a flat object at its
fingertips or above it, a pinch holds it at the fingertips, and either resists little of the
torque of an object's unseen mass (in clutter, the planner's first choices had lifted hammers,
rings and spatulas 15 times of 41, the rest 296 of 355). A grasp is of a standing object when
the highest point between its fingers (grasp_top) is above what a pinch takes for lying flat
(PinchParams.max_top). Measured in docs/measurements.md (2026-12-24, evening): over ten seeds
of the lab eval, clutter 315 against 311 of 396, single objects 912 against 911.
"""

from __future__ import annotations

import numpy as np


def ranked(
    scores: np.ndarray,
    depths: np.ndarray,
    top_k: int,
    deep_first: int,
    pinches: np.ndarray | None = None,
    standing: np.ndarray | None = None,
) -> np.ndarray:
    """Indices of the top_k grasps, best first: the `deep_first` best-scored ordered by depth
    (N,), ascending, those with depth 0 last among them; then the others by score.
    deep_first 0 or 1 ranks by score alone. Ties keep the order of the input.

    pinches (N,) bool marks pinch grasps, which hold the object at the fingertips by design:
    the order above is the held grasps'; each pinch goes in before the first held grasp from
    which on it outscores every held grasp left.

    standing (N,) bool marks grasps of standing objects: its held grasps, in the order above,
    come before all the others, which follow in that order among themselves.
    """
    scores = np.asarray(scores, float)
    pinch = np.zeros(len(scores), bool) if pinches is None else np.asarray(pinches, bool)
    first = np.zeros(len(scores), bool) if standing is None else np.asarray(standing, bool)
    first = first & ~pinch
    order = np.concatenate(
        [
            _merged(scores, depths, deep_first, first, np.zeros(len(scores), bool)),
            _merged(scores, depths, deep_first, ~first & ~pinch, pinch),
        ]
    )
    return order[:top_k]


def _merged(
    scores: np.ndarray, depths: np.ndarray, deep_first: int, held: np.ndarray, pinch: np.ndarray
) -> np.ndarray:
    """The held grasps (mask) in ranked's order, the pinches (mask) put in among them."""
    held_index = np.flatnonzero(held)
    by_score = held_index[np.argsort(-scores[held_index], kind="stable")]
    head, tail = by_score[:deep_first], by_score[deep_first:]
    depth = np.asarray(depths)[head]
    head = head[np.argsort(np.where(depth > 0.0, depth, np.inf), kind="stable")]
    order = np.concatenate([head, tail])
    if pinch.any():
        left = np.maximum.accumulate(scores[order][::-1])[::-1]  # best held score from k on
        extra = np.flatnonzero(pinch)
        extra = extra[np.argsort(-scores[extra], kind="stable")]
        where = np.searchsorted(-left, -scores[extra], side="right")
        order = np.insert(order, where, extra)
    return order
