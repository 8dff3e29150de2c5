"""Stage 6 learning: fit and compare grasp classifiers on a labelled set of the features.

The labels come from elsewhere (the offline laboratory, `lab/training.py`, makes them
with the simulator's lift tester); here only arrays: balancing (as many failures as successes,
like the paper's 300), k-fold cross-validation of several classifiers (accuracy and ROC-AUC),
the first-ranked candidate's success on held-out scenes, and the chosen classifier refitted on
the whole set as a `GraspClassifier` with its report.

The choice: the best ROC-AUC among the classifiers that predict 1000 candidates within
PREDICT_BUDGET_MS. The planner scores every candidate that survives collision checking (hundreds
per plan) inside its 100 ms budget for 1000, and an RBF SVM's cost grows with its support vectors
(some 20 ms for 200 candidates with 2300 of them).
"""

from __future__ import annotations

import logging
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import clone
from sklearn.calibration import CalibratedClassifierCV
from sklearn.ensemble import HistGradientBoostingClassifier, RandomForestClassifier
from sklearn.kernel_approximation import Nystroem
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import (
    GroupKFold,
    StratifiedGroupKFold,
    StratifiedKFold,
    cross_validate,
)
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from stair_grasp.grasp_planner.classifier import FEATURE_SCHEMA_HASH, GraspClassifier
from stair_grasp.grasp_planner.features import FEATURE_NAMES

log = logging.getLogger(__name__)

#: The longest a chosen classifier may take to predict 1000 candidates (ms, as cross-validation
#: timed it): half the planner's budget for the whole plan.
PREDICT_BUDGET_MS = 50.0


def _svm() -> Any:
    return CalibratedClassifierCV(SVC(C=3.0, gamma="scale"), ensemble=False, cv=3)


def _kernel_logistic() -> Any:
    """Logistic regression on a Nystroem approximation of the SVM's RBF kernel (the same width:
    SVC's gamma="scale" on standardised features): about the SVM's ROC-AUC, predicting in a
    tenth of its time, as 500 components stand in for its thousands of support vectors."""
    return make_pipeline(
        Nystroem(gamma=1.0 / len(FEATURE_NAMES), n_components=500),
        LogisticRegression(C=10.0, max_iter=5000),
    )


#: The classifiers `train` compares: each a scaler and an estimator with predict_proba.
CLASSIFIERS: dict[str, Callable[[], Any]] = {
    "logistic": lambda: LogisticRegression(C=1.0, max_iter=2000),
    "svm": _svm,
    "kernel_logistic": _kernel_logistic,
    "boosting": lambda: HistGradientBoostingClassifier(
        max_iter=300, learning_rate=0.05, max_leaf_nodes=15, l2_regularization=1.0
    ),
    "forest": lambda: RandomForestClassifier(n_estimators=300, min_samples_leaf=2),
}


def make_classifier(name: str, seed: int = 0) -> Pipeline:
    """A fresh, unfitted pipeline (standardise, then classifier `name`)."""
    estimator = CLASSIFIERS[name]()
    seeds = [k for k in estimator.get_params() if k.split("__")[-1] == "random_state"]
    estimator.set_params(**dict.fromkeys(seeds, seed))
    return make_pipeline(StandardScaler(), estimator)


@dataclass(frozen=True)
class LabelledSet:
    """Features X (n, len(FEATURE_NAMES)), labels y (n,), each row's scene seed (n,) and lift
    outcome (n,)."""

    X: np.ndarray
    y: np.ndarray
    groups: np.ndarray
    reasons: np.ndarray

    def save(self, path: str | Path) -> None:
        """Write the set as a plain .npz (no pickles), with the feature names and schema."""
        np.savez_compressed(
            path, X=self.X, y=self.y, groups=self.groups, reasons=self.reasons.astype(str),
            feature_names=np.array(FEATURE_NAMES), schema=np.array(FEATURE_SCHEMA_HASH),
        )  # fmt: skip

    @classmethod
    def concatenate(cls, sets: Sequence[LabelledSet]) -> LabelledSet:
        """The rows of all `sets`, in order (an empty set if none)."""
        if not sets:
            empty = np.zeros(0)
            no_features = empty.reshape(0, len(FEATURE_NAMES))
            return cls(no_features, empty.astype(int), empty, np.zeros(0, dtype=str))
        columns = zip(*((s.X, s.y, s.groups, s.reasons) for s in sets), strict=True)
        return cls(*(np.concatenate(c) for c in columns))

    @classmethod
    def load_all(cls, paths: Sequence[str | Path]) -> LabelledSet:
        """The rows of the sets at `paths`, together; ValueError if two of them share a scene
        (cross-validation by scene would then see one scene on both sides)."""
        sets = [cls.load(p) for p in paths]
        seen: set[int] = set()
        for path, labelled in zip(paths, sets, strict=True):
            scenes = set(np.unique(labelled.groups).tolist())
            if shared := scenes & seen:
                raise ValueError(f"{path}: scenes {sorted(shared)[:5]} are in an earlier set too")
            seen |= scenes
        return cls.concatenate(sets)

    @classmethod
    def load(cls, path: str | Path) -> LabelledSet:
        """Read a set written by save; ValueError if unreadable or of another feature schema."""
        try:
            with np.load(path, allow_pickle=False) as f:
                if str(f["schema"]) != FEATURE_SCHEMA_HASH:
                    raise ValueError(f"{path}: features of another schema ({f['schema']})")
                return cls(f["X"], f["y"].astype(int), f["groups"], f["reasons"])
        except (OSError, KeyError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a labelled set: {exc}") from None


def balanced(data: LabelledSet, seed: int) -> LabelledSet:
    """As many failures as successes: the larger class is subsampled at random."""
    rng = np.random.default_rng(seed)
    pos, neg = np.flatnonzero(data.y == 1), np.flatnonzero(data.y == 0)
    n = min(len(pos), len(neg))
    keep = np.sort(np.concatenate([rng.permutation(pos)[:n], rng.permutation(neg)[:n]]))
    return LabelledSet(data.X[keep], data.y[keep], data.groups[keep], data.reasons[keep])


def compare(data: LabelledSet, names: Sequence[str], folds: int, seed: int) -> dict[str, Any]:
    """Per classifier: k-fold CV accuracy and ROC-AUC (mean, std), shuffled stratified folds as
    the paper, and folds that keep each scene's candidates together (a harder, fairer split);
    and its prediction time per 1000 candidates (ms, the stratified folds' scoring time)."""
    splits = {
        "stratified": StratifiedKFold(folds, shuffle=True, random_state=seed),
        "by_scene": StratifiedGroupKFold(folds, shuffle=True, random_state=seed),
    }
    out: dict[str, Any] = {}
    for name in names:
        row: dict[str, Any] = {}
        for split, cv in splits.items():
            scores = cross_validate(
                make_classifier(name, seed),
                data.X,
                data.y,
                groups=data.groups if split == "by_scene" else None,
                cv=cv,
                scoring=("accuracy", "roc_auc"),
            )
            row[split] = {
                metric: [
                    float(scores[f"test_{metric}"].mean()),
                    float(scores[f"test_{metric}"].std()),
                ]
                for metric in ("accuracy", "roc_auc")
            }
            if split == "stratified":  # each fold scores its test part once per metric
                per_row = scores["score_time"].sum() / (2 * len(data.y))
                row["predict_ms_per_1000"] = float(per_row * 1e6)
        out[name] = row
        log.info("%s: %s", name, row)
    return out


def top_pick(raw: LabelledSet, name: str, folds: int, seed: int) -> dict[str, float]:
    """What selection gets: per held-out scene, the success of the candidate the classifier
    (fitted on the balanced other scenes) ranks first, beside a random candidate's mean."""
    scenes = np.unique(raw.groups)
    folds = min(folds, len(scenes))
    if folds < 2:
        return {}
    top, rand = [], []
    for train_idx, test_idx in GroupKFold(folds).split(raw.X, raw.y, raw.groups):
        part = LabelledSet(*(a[train_idx] for a in (raw.X, raw.y, raw.groups, raw.reasons)))
        part = balanced(part, seed)
        if len(np.unique(part.y)) < 2:
            continue
        model = make_classifier(name, seed).fit(part.X, part.y)
        score = model.predict_proba(raw.X[test_idx])[:, 1]
        for g in np.unique(raw.groups[test_idx]):
            here = raw.groups[test_idx] == g
            top.append(raw.y[test_idx][here][np.argmax(score[here])])
            rand.append(raw.y[test_idx][here].mean())
    return {"top1_success": float(np.mean(top)), "random_success": float(np.mean(rand))}


def choose(comparison: dict[str, Any]) -> str:
    """The classifier with the best stratified CV ROC-AUC among those within PREDICT_BUDGET_MS
    (predict_ms_per_1000; unknown: within), or the fastest if none is."""
    ms = {n: row.get("predict_ms_per_1000", 0.0) for n, row in comparison.items()}
    fast = [n for n in comparison if ms[n] <= PREDICT_BUDGET_MS]
    if not fast:
        return min(ms, key=ms.__getitem__)
    return max(fast, key=lambda n: comparison[n]["stratified"]["roc_auc"][0])


def fit_best(data: LabelledSet, comparison: dict[str, Any], seed: int) -> tuple[str, Pipeline]:
    """The chosen classifier (`choose`), fitted on the whole set."""
    best = choose(comparison)
    model = clone(make_classifier(best, seed)).fit(data.X, data.y)
    return best, model


def learn(
    raw: LabelledSet, classifiers: Sequence[str], folds: int, seed: int
) -> tuple[GraspClassifier, dict[str, Any]]:
    """Balance `raw`, compare `classifiers` by (at most) `folds`-fold CV, refit the best: the
    model and its report (JSON-ready). ValueError if the set holds one outcome only."""
    if len(np.unique(raw.y)) < 2:
        raise ValueError(f"the lift tests gave only one outcome ({raw.y.sum()} of {len(raw.y)})")
    data = balanced(raw, seed)
    used = min(folds, int(np.bincount(data.y).min()))
    comparison = compare(data, classifiers, used, seed)
    best, model = fit_best(data, comparison, seed)
    outcomes, counts = np.unique(raw.reasons, return_counts=True)
    report = {
        "feature_schema_hash": FEATURE_SCHEMA_HASH,
        "scenes": len(np.unique(raw.groups)),
        "labelled": len(raw.y),
        "successes": int(raw.y.sum()),
        "balanced": len(data.y),
        "folds": used,
        "outcomes": {str(k): int(v) for k, v in zip(outcomes, counts, strict=True)},
        "comparison": comparison,
        "chosen": best,
        "chosen_top_pick": top_pick(raw, best, folds, seed),
    }
    return GraspClassifier(model, report), report
