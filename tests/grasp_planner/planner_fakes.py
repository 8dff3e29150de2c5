"""Shared by the planner's tests: a grasp scorer fitted here, the packaged model's stand-in."""

from __future__ import annotations

import numpy as np
from sklearn.linear_model import LogisticRegression

from stair_grasp.grasp_planner.features import FEATURE_NAMES


class FittedScorer:
    """A small logistic model of the 19 features, fitted here: more points between the fingers
    scores higher (a stand-in for the packaged grasp classifier)."""

    def __init__(self) -> None:
        rng = np.random.default_rng(0)
        X = rng.normal(size=(400, len(FEATURE_NAMES))) * 20 + 20
        self.model = LogisticRegression(max_iter=1000).fit(X, X[:, 1] > 25)

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        return self.model.predict_proba(features)[:, 1]
