"""The grasp classifier: scores, a safe model file, refusal of other feature schemas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skops.io as sio
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from stair_grasp.grasp_planner import classifier, features, object_features
from stair_grasp.grasp_planner.classifier import GraspClassifier
from stair_grasp.grasp_planner.errors import ModelError
from stair_grasp.grasp_planner.features import FEATURE_NAMES, HAND_FEATURE_NAMES

N_FEATURES = len(FEATURE_NAMES)


def _data(n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, N_FEATURES))
    return X, (X[:, 1] - X[:, 7] > 0).astype(int)


@pytest.fixture(scope="module")
def fitted() -> GraspClassifier:
    X, y = _data()
    model = make_pipeline(StandardScaler(), LogisticRegression()).fit(X, y)
    return GraspClassifier(model, {"note": "test"})


def test_scores_are_probabilities_of_success(fitted: GraspClassifier) -> None:
    X, y = _data(100, seed=1)
    p = fitted.predict_proba(X)
    assert p.shape == (100,) and np.all((p >= 0) & (p <= 1))
    assert np.mean((p > 0.5) == y) > 0.9
    assert fitted.predict_proba(np.zeros((0, N_FEATURES))).shape == (0,)


@pytest.mark.parametrize(
    "bad", [np.zeros((3, N_FEATURES - 1)), np.zeros(N_FEATURES), np.full((2, N_FEATURES), np.nan)]
)
def test_bad_features_are_refused(fitted: GraspClassifier, bad: np.ndarray) -> None:
    with pytest.raises(ModelError):
        fitted.predict_proba(bad)


def test_a_saved_model_loads_and_scores_the_same(fitted: GraspClassifier, tmp_path: Path) -> None:
    path = fitted.save(tmp_path / "m.skops")
    loaded = GraspClassifier.load(path)
    X, _ = _data(50, seed=2)
    np.testing.assert_allclose(loaded.predict_proba(X), fitted.predict_proba(X))
    assert loaded.report == {"note": "test"}


def test_a_model_of_another_feature_schema_is_refused(
    fitted: GraspClassifier, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = fitted.save(tmp_path / "m.skops")
    monkeypatch.setattr(features, "LOCAL_RADIUS", features.LOCAL_RADIUS * 2)
    with pytest.raises(ModelError, match="feature schema"):
        GraspClassifier.load(path)


def test_the_schema_hash_follows_the_feature_names_and_their_constants(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    every, hand = classifier.schema_hash(FEATURE_NAMES), classifier.schema_hash(HAND_FEATURE_NAMES)
    assert classifier.schema_hash((*FEATURE_NAMES[:-1], "other")) != every != hand
    monkeypatch.setattr(object_features, "OBJECT_CELL", 0.02)
    assert classifier.schema_hash(FEATURE_NAMES) != every  # the object features changed
    assert classifier.schema_hash(HAND_FEATURE_NAMES) == hand  # a model of the hand's alone not


def test_a_model_of_some_features_scores_from_all_of_them(tmp_path: Path) -> None:
    X, y = _data()
    hand = [FEATURE_NAMES.index(n) for n in HAND_FEATURE_NAMES]
    estimator = make_pipeline(StandardScaler(), LogisticRegression()).fit(X[:, hand], y)
    model = GraspClassifier(estimator, {}, HAND_FEATURE_NAMES)
    loaded = GraspClassifier.load(model.save(tmp_path / "hand.skops"))
    assert loaded.names == HAND_FEATURE_NAMES
    np.testing.assert_allclose(loaded.predict_proba(X), estimator.predict_proba(X[:, hand])[:, 1])


def test_a_model_of_features_the_planner_does_not_compute_is_refused(tmp_path: Path) -> None:
    X, y = _data()
    estimator = LogisticRegression().fit(X[:, :2], y)
    with pytest.raises(ModelError, match="not among"):
        GraspClassifier(estimator, {}, ("contact_local", "colour"))
    path = tmp_path / "foreign.skops"
    model = GraspClassifier(estimator, {}, FEATURE_NAMES[:2])
    model.names = ("contact_local", "colour")  # as a file from another planner would say
    model.schema_hash = classifier.schema_hash(model.names)
    model.save(path)
    with pytest.raises(ModelError, match="not among"):
        GraspClassifier.load(path)


class Gadget:
    """A type no model file may hold."""

    def __init__(self) -> None:
        self.payload = "anything"


def test_a_file_with_untrusted_types_is_refused_before_loading(tmp_path: Path) -> None:
    path = tmp_path / "evil.skops"
    sio.dump({"format": classifier.MODEL_FORMAT, "estimator": Gadget()}, path)
    with pytest.raises(ModelError, match="refusing"):
        GraspClassifier.load(path)


@pytest.mark.parametrize("content", [b"", b"not a zip file", b"PK\x03\x04broken"])
def test_a_damaged_or_foreign_file_is_refused(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.skops"
    path.write_bytes(content)
    with pytest.raises(ModelError):
        GraspClassifier.load(path)


def test_a_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ModelError):
        GraspClassifier.load(tmp_path / "none.skops")


def test_a_skops_file_that_is_not_a_grasp_model_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.skops"
    sio.dump({"format": "something else"}, path)
    with pytest.raises(ModelError, match="not a grasp model"):
        GraspClassifier.load(path)


def test_the_packaged_model_loads_and_matches_these_features() -> None:
    model = GraspClassifier.load()
    assert model.report["feature_schema_hash"] == model.schema_hash
    p = model.predict_proba(np.zeros((4, len(features.FEATURE_NAMES))))
    assert p.shape == (4,) and np.all((p >= 0) & (p <= 1))


def test_every_classifier_training_compares_saves_and_loads(tmp_path: Path) -> None:
    from stair_grasp.grasp_planner import training

    X, y = _data(80)
    small = {  # the same types, quicker (and no more kernel components than samples)
        "forest": {"n_estimators": 5},
        "boosting": {"max_iter": 5},
        "kernel_logistic": {"nystroem__n_components": 40},
    }
    for name in training.CLASSIFIERS:
        pipeline = training.make_classifier(name)
        pipeline[-1].set_params(**small.get(name, {}))
        model = GraspClassifier(pipeline.fit(X, y))
        loaded = GraspClassifier.load(model.save(tmp_path / f"{name}.skops"))
        np.testing.assert_allclose(loaded.predict_proba(X), model.predict_proba(X))


def test_a_model_of_the_other_primitive_is_refused() -> None:
    held = GraspClassifier.load()
    pinch = GraspClassifier.load(primitive="pinch")
    assert (held.primitive, pinch.primitive) == ("held", "pinch")
    with pytest.raises(ModelError, match="a model of held grasps, not of pinch grasps"):
        GraspClassifier.load(classifier.PACKAGED_MODEL, primitive="pinch")
    with pytest.raises(ModelError, match="train --primitive held"):
        GraspClassifier.load(classifier.PACKAGED_PINCH_MODEL)
