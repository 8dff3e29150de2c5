"""Learning on labelled arrays: balancing, the classifier comparison, refitting, the report."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.grasp_planner import training
from stair_grasp.grasp_planner.classifier import FEATURE_SCHEMA_HASH, GraspClassifier
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.training import LabelledSet

N_FEATURES = len(FEATURE_NAMES)


def separable(n: int = 240, positives: float = 0.25, seed: int = 0) -> LabelledSet:
    rng = np.random.default_rng(seed)
    y = (rng.random(n) < positives).astype(int)
    X = rng.normal(size=(n, N_FEATURES))
    X[:, :3] += 3.0 * y[:, None]  # contact: successes have more of the object in the hand
    return LabelledSet(X, y, np.arange(n) // 8, np.where(y == 1, "lifted", "dropped"))


def test_balancing_keeps_every_success_and_as_many_failures() -> None:
    data = separable()
    out = training.balanced(data, seed=0)
    assert out.y.sum() == data.y.sum() == len(out.y) - out.y.sum()
    assert len({tuple(r) for r in out.X}) == len(out.X)


def test_the_comparison_measures_every_classifier_under_both_splits() -> None:
    data = training.balanced(separable(), seed=0)
    result = training.compare(data, ["logistic", "svm"], folds=3, seed=0)
    assert set(result) == {"logistic", "svm"}
    for row in result.values():
        assert row["predict_ms_per_1000"] > 0.0
        for split in ("stratified", "by_scene"):
            acc, auc = row[split]["accuracy"], row[split]["roc_auc"]
            assert 0.85 < acc[0] <= 1.0 and 0.9 < auc[0] <= 1.0 and acc[1] >= 0.0


def test_the_best_by_roc_auc_is_refitted() -> None:
    data = training.balanced(separable(), seed=0)
    comparison = {
        "logistic": {"stratified": {"roc_auc": [0.7, 0.1]}, "predict_ms_per_1000": 0.1},
        "svm": {"stratified": {"roc_auc": [0.9, 0.1]}, "predict_ms_per_1000": 9.0},
    }
    name, model = training.fit_best(data, comparison, seed=0)
    assert name == "svm" and model.predict_proba(data.X).shape == (len(data.y), 2)


def test_the_best_within_the_prediction_budget_is_chosen() -> None:
    budget = training.PREDICT_BUDGET_MS
    comparison = {
        "svm": {"stratified": {"roc_auc": [0.90, 0.01]}, "predict_ms_per_1000": 2 * budget},
        "boosting": {"stratified": {"roc_auc": [0.85, 0.01]}, "predict_ms_per_1000": budget / 5},
        "logistic": {"stratified": {"roc_auc": [0.80, 0.01]}, "predict_ms_per_1000": budget / 50},
    }
    assert training.choose(comparison) == "boosting"
    del comparison["svm"]["predict_ms_per_1000"]  # a report from before the timings
    assert training.choose(comparison) == "svm"
    slow = {n: {**row, "predict_ms_per_1000": 3 * budget} for n, row in comparison.items()}
    slow["logistic"]["predict_ms_per_1000"] = 2 * budget
    assert training.choose(slow) == "logistic"  # none within: the fastest


def test_learn_gives_a_model_with_its_report(tmp_path) -> None:
    data = separable()
    model, report = training.learn(data, ("logistic", "svm"), folds=3, seed=0)
    n_ok = int(data.y.sum())
    assert report["outcomes"] == {"lifted": n_ok, "dropped": len(data.y) - n_ok}
    assert report["chosen"] in ("logistic", "svm") and report["folds"] == 3
    assert report["balanced"] == 2 * n_ok and report["labelled"] == len(data.y)
    assert report["scenes"] == len(np.unique(data.groups))
    loaded = GraspClassifier.load(model.save(tmp_path / "m.skops"))
    assert loaded.report["comparison"].keys() == {"logistic", "svm"}
    assert loaded.schema_hash == report["feature_schema_hash"] == FEATURE_SCHEMA_HASH
    pick = report["chosen_top_pick"]
    assert pick["top1_success"] > pick["random_success"]  # contact separates the classes here


def test_one_outcome_only_is_a_clear_error() -> None:
    data = separable()
    data = LabelledSet(data.X, np.zeros_like(data.y), data.groups, data.reasons)
    with pytest.raises(ValueError, match="only one outcome"):
        training.learn(data, ("logistic",), folds=10, seed=0)


def test_a_labelled_set_round_trips_through_a_plain_npz(tmp_path) -> None:
    data = separable(40)
    data.save(tmp_path / "d.npz")
    back = LabelledSet.load(tmp_path / "d.npz")
    np.testing.assert_array_equal(back.X, data.X)
    np.testing.assert_array_equal(back.reasons, data.reasons)
    np.savez(tmp_path / "other.npz", X=data.X, schema=np.array("0000"))
    with pytest.raises(ValueError, match="another schema"):
        LabelledSet.load(tmp_path / "other.npz")
    with pytest.raises(ValueError):
        LabelledSet.load(tmp_path / "missing.npz")


def test_labelled_sets_concatenate_row_by_row() -> None:
    a, b = separable(40), separable(20)
    both = LabelledSet.concatenate([a, b])
    np.testing.assert_array_equal(both.X, np.concatenate([a.X, b.X]))
    np.testing.assert_array_equal(both.groups[40:], b.groups)
    assert list(both.reasons[38:42]) == [*a.reasons[38:], *b.reasons[:2]]
    none = LabelledSet.concatenate([])
    assert none.X.shape == (0, len(FEATURE_NAMES)) and len(none.y) == 0
    assert none.reasons.dtype.kind == "U" and len(none.reasons) == 0
