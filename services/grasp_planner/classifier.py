"""Stage 6 of Table 1: the grasp classifier, P(success | the features), and its model file.

A model file is skops' safe format (no pickle): a dict holding the file format and version, the
feature schema hash it was trained on, the feature names, the fitted scikit-learn estimator and
the training report. A model is fitted on some of the planner's features (features.FEATURE_NAMES;
those of models trained before the object features came are the hand's alone) and picks its
columns by name. Loading lists the file's types first and refuses any outside skops' defaults and
TRUSTED_TYPES, so a file cannot run code; a file whose features are not the planner's, or whose
schema hash differs from what this code computes for its feature names, is refused too (retrain
with `stair-grasp train`), and so is a model of the other grasp primitive: held grasps and
pinches (`train --primitive`) share the features, not the meaning of a score.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import skops.io as sio
from numpy.typing import ArrayLike

from stair_grasp.grasp_planner import features, grasp_geometry, object_features, occlusion
from stair_grasp.grasp_planner.errors import ModelError

MODEL_FORMAT = "stair.grasp_model"
MODEL_VERSION = 1
#: The model that ships in the package, written by `stair-grasp train`.
PACKAGED_MODEL = Path(__file__).with_name("grasp_model.skops")
#: The pinch classifier that ships, written by `stair-grasp train --primitive pinch`.
PACKAGED_PINCH_MODEL = Path(__file__).with_name("pinch_model.skops")
#: The grasp primitives a model scores: held palms (conventions.md) and pinches (pinch.py).
PRIMITIVES = ("held", "pinch")
#: Types a model file may hold beyond those skops trusts by default (scikit-learn's estimators,
#: builtins, numpy arrays): the tree structures of the tree ensembles and the calibration of the
#: SVM, all of them plain data (training.CLASSIFIERS' models need no more).
TRUSTED_TYPES: tuple[str, ...] = (
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",
    "sklearn.tree._tree.Tree",
)


def schema_hash(names: Sequence[str]) -> str:
    """Hash of what the features `names` mean: names, version and the constants that shape them
    (the object features' only when some of them are among the names, so a model of the hand's
    features alone keeps its hash)."""
    schema: dict[str, Any] = {
        "names": list(names),
        "version": features.FEATURES_VERSION,
        "local_radius": features.LOCAL_RADIUS,
        "hand_centre_depth": features.HAND_CENTRE_DEPTH,
        "voxel": features.FEATURE_VOXEL,
        "min_svd_points": features.MIN_SVD_POINTS,
        "palm_front_depth": grasp_geometry.PALM_FRONT_DEPTH,
        "seen_margin": occlusion.SEEN_MARGIN,
    }
    if set(names) & set(object_features.OBJECT_FEATURE_NAMES):
        schema["object"] = [
            object_features.OBJECT_FLOOR,
            object_features.OBJECT_GAP,
            object_features.OBJECT_CELL,
            object_features.OBJECT_REACH,
        ]
    blob = json.dumps(schema, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


#: The schema of every feature the planner computes (features.FEATURE_NAMES).
FEATURE_SCHEMA_HASH = schema_hash(features.FEATURE_NAMES)


class GraspClassifier:
    """A fitted scikit-learn classifier of some of the features (class 1 = the grasp held).

    estimator: anything with predict_proba of shape (n, 2), e.g. a Pipeline; report: what
    training measured (JSON-ready), saved with the model; names: the features it was fitted on,
    in order, among features.FEATURE_NAMES (ModelError if not).
    """

    def __init__(
        self,
        estimator: Any,
        report: dict[str, Any] | None = None,
        names: Sequence[str] = features.FEATURE_NAMES,
    ) -> None:
        unknown = [n for n in names if n not in features.FEATURE_NAMES]
        if unknown:
            raise ModelError(f"the model's features {unknown} are not among the planner's")
        self.estimator = estimator
        self.report = dict(report or {})
        self.names = tuple(names)
        self.schema_hash = schema_hash(self.names)
        self._columns = [features.FEATURE_NAMES.index(n) for n in self.names]

    def predict_proba(self, X: ArrayLike) -> np.ndarray:
        """P(success) (M,) of features X of shape (M, len(FEATURE_NAMES)), all the planner's."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != len(features.FEATURE_NAMES):
            raise ModelError(
                f"features must have shape (M, {len(features.FEATURE_NAMES)}), got {X.shape}"
            )
        if len(X) == 0:
            return np.zeros(0)
        if not np.all(np.isfinite(X)):
            raise ModelError("features must be finite")
        proba = np.asarray(self.estimator.predict_proba(X[:, self._columns]))
        return np.asarray(proba[:, 1], dtype=float)

    def save(self, path: str | Path) -> Path:
        """Write the model file (skops); returns its path."""
        path = Path(path)
        doc = {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "feature_schema_hash": self.schema_hash,
            "feature_names": list(self.names),
            "estimator": self.estimator,
            "report": json.dumps(self.report),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        sio.dump(doc, path)
        return path

    @property
    def primitive(self) -> str:
        """The grasps the model was trained on (one of PRIMITIVES; "held" if its report says
        nothing, as models from before pinches)."""
        return str(self.report.get("settings", {}).get("primitive", "held"))

    @classmethod
    def load(cls, path: str | Path | None = None, primitive: str = "held") -> GraspClassifier:
        """Read a model file (None: the packaged model of `primitive`); ModelError if missing,
        unsafe, trained on another feature schema or on the other primitive."""
        if path is None:
            path = PACKAGED_PINCH_MODEL if primitive == "pinch" else PACKAGED_MODEL
        path = Path(path)
        try:
            untrusted = set(sio.get_untrusted_types(file=path))
        except (OSError, zipfile.BadZipFile, ValueError, KeyError) as exc:
            raise ModelError(f"{path}: not a readable grasp model file: {exc}") from None
        unsafe = sorted(untrusted - set(TRUSTED_TYPES))
        if unsafe:
            raise ModelError(f"{path}: refusing to load types it may not hold: {unsafe}")
        try:
            doc = sio.load(path, trusted=sorted(untrusted))
        except Exception as exc:  # skops raises many kinds on a damaged file
            raise ModelError(f"{path}: cannot load the grasp model: {exc}") from None
        if not isinstance(doc, dict) or doc.get("format") != MODEL_FORMAT:
            raise ModelError(f"{path}: not a grasp model (format {MODEL_FORMAT!r} expected)")
        if doc.get("version") != MODEL_VERSION:
            raise ModelError(f"{path}: model version {doc.get('version')!r}, not {MODEL_VERSION}")
        names = doc.get("feature_names")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ModelError(f"{path}: the model does not name its features")
        if doc.get("feature_schema_hash") != schema_hash(names):
            raise ModelError(
                f"{path}: trained on feature schema {doc.get('feature_schema_hash')!r}, but these "
                f"features are {schema_hash(names)!r}; retrain it with `stair-grasp train`"
            )
        estimator = doc.get("estimator")
        if not hasattr(estimator, "predict_proba"):
            raise ModelError(f"{path}: the model holds no classifier")
        try:
            report = json.loads(doc.get("report", "{}"))
        except (TypeError, json.JSONDecodeError):
            report = {}
        try:
            model = cls(estimator, report, names)
        except ModelError as exc:
            raise ModelError(f"{path}: {exc}; retrain it with `stair-grasp train`") from None
        if model.primitive != primitive:
            raise ModelError(
                f"{path}: a model of {model.primitive} grasps, not of {primitive} grasps "
                f"(train one with `stair-grasp train --primitive {primitive}`)"
            )
        return model
