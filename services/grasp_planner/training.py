"""`stair-grasp train`: label candidates in simulation, compare classifiers, write the model.

1. Scenes of the training classes (the simulator's TRAIN_CLASSES: the paper's plates, bowls and
   blocks), single objects and a share of clutter, drawn by the simulator from seeds.
2. Each scene is perceived as the robot perceives it: the simulator renders its time-of-flight
   and stereo cameras, and perception fuses the frames into a cloud with the table plane.
3. The planner's own pipeline (hand-only: no arm IK, as for the floating hand) makes the
   collision-free candidates and their 19 features; a random sample of them per scene is tried
   with the simulator's floating-hand lift test, and the outcome is the label.
4. The labelled set is balanced (as many failures as successes, like the paper's 300), several
   classifiers are compared by 10-fold cross-validation (accuracy and ROC-AUC), and the best by
   ROC-AUC is refitted on the whole set and written with its report.

This is an offline tool that drives other parts in-process: the simulator (scenes, cameras,
lift tester) and perception (fusion) are imported inside the functions that use them, never at
module level, so the planner service itself imports neither. Scenes run in spawned worker
processes (MuJoCo rendering and physics per process).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import time
import zipfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation
from sklearn.base import clone
from sklearn.calibration import CalibratedClassifierCV
from sklearn.ensemble import HistGradientBoostingClassifier, RandomForestClassifier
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
from stair_grasp.grasp_planner.errors import PlannerError
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.scene_input import SceneInput
from stair_grasp.grasp_planner.settings import PlannerSettings
from stair_grasp.schemas import Grasp, GraspList

log = logging.getLogger(__name__)

#: Scene seeds of training start here (evaluation draws its own, from another range).
TRAIN_SEED_BASE = 10_000


@dataclass(frozen=True)
class TrainingSettings:
    """How much data `train` makes and how it compares classifiers."""

    scenes: int = 48
    clutter_fraction: float = 0.25  # share of the scenes that are clutter of the training classes
    grasps_per_scene: int = 50  # candidates lift-tested per scene (fewer if fewer exist)
    classes: tuple[str, ...] = ()  # () = the simulator's training classes
    folds: int = 10
    seed: int = 0
    workers: int = 2
    classifiers: tuple[str, ...] = ("logistic", "svm", "boosting", "forest")

    def __post_init__(self) -> None:
        if self.scenes < 1 or self.grasps_per_scene < 1 or self.folds < 2 or self.workers < 1:
            raise ValueError("scenes, grasps_per_scene, workers must be >= 1 and folds >= 2")
        if not 0.0 <= self.clutter_fraction <= 1.0:
            raise ValueError("clutter_fraction must be in [0, 1]")
        unknown = set(self.classifiers) - set(CLASSIFIERS)
        if unknown or not self.classifiers:
            raise ValueError(f"classifiers must be among {sorted(CLASSIFIERS)}, got {unknown}")


def _svm() -> Any:
    return CalibratedClassifierCV(SVC(C=3.0, gamma="scale"), ensemble=False, cv=3)


#: The classifiers `train` compares: each a scaler and an estimator with predict_proba.
CLASSIFIERS: dict[str, Callable[[], Any]] = {
    "logistic": lambda: LogisticRegression(C=1.0, max_iter=2000),
    "svm": _svm,
    "boosting": lambda: HistGradientBoostingClassifier(
        max_iter=300, learning_rate=0.05, max_leaf_nodes=15, l2_regularization=1.0
    ),
    "forest": lambda: RandomForestClassifier(n_estimators=300, min_samples_leaf=2),
}


def make_classifier(name: str, seed: int = 0) -> Pipeline:
    """A fresh, unfitted pipeline (standardise, then classifier `name`)."""
    estimator = CLASSIFIERS[name]()
    if "random_state" in estimator.get_params():
        estimator.set_params(random_state=seed)
    return make_pipeline(StandardScaler(), estimator)


# --- the simulated chain: scene -> perceived cloud -> candidates -> lift labels -----------------


class ConstantScorer:
    """Scores every candidate 0.5: the planner's ranking then leaves them in candidate order."""

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        return np.full(len(features), 0.5)


def make_scene(seed: int, clutter: bool, classes: Sequence[str]) -> Any:
    """A settled simulator scene (single object or clutter) of the given classes."""
    from stair_grasp.simulator import scenes

    if clutter:
        return scenes.clutter_scene(seed, n_objects=6, classes=tuple(classes))
    return scenes.single_object_scene(seed, classes=tuple(classes))


def perceive(scene: Any, seed: int, captures: int = 1) -> list[SceneInput]:
    """Clouds perception makes of the simulator's ToF and stereo frames of `scene`, one per
    capture (each capture with its own sensor noise)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from stair_grasp.grasp_planner.scene_input import from_scene
    from stair_grasp.perception.inputs import SensorFrame
    from stair_grasp.perception.pipeline import Pipeline as Perception
    from stair_grasp.perception.settings import PerceptionSettings
    from stair_grasp.simulator import sensors, textures
    from stair_grasp.simulator.world import World

    world = World(scene, prepare=lambda spec, sc: textures.apply_textures(spec, sc, seed))
    mujoco.mj_forward(world.model, world.data)
    rig = sensors.default_rig(
        world.model, sensors.ToFSettings(seed=seed), sensors.StereoSettings(seed=seed + 1)
    )
    clouds = []
    try:
        tof_info, stereo_info = rig.infos()
        for _ in range(captures):
            frames = {
                "tof": SensorFrame("tof", tof_info, rig.tof.capture(world.data)),
                "stereo": SensorFrame("stereo", stereo_info, rig.stereo.capture(world.data)),
            }
            message, _ = Perception(PerceptionSettings(seed=seed)).run(frames, [])
            clouds.append(from_scene(message, source=f"simulated scene {scene.seed}"))
    finally:
        rig.close()
    return clouds


def palm_matrix(grasp: Grasp) -> np.ndarray:
    """The grasp's palm pose as a 4x4 matrix in `base`."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(grasp.palm_pose.quaternion).as_matrix()
    T[:3, 3] = grasp.palm_pose.position
    return T


def features_of(grasps: Sequence[Grasp]) -> np.ndarray:
    """The grasps' features (G, 19) in FEATURE_NAMES order."""
    return np.array([[g.features[n] for n in FEATURE_NAMES] for g in grasps]).reshape(-1, 19)


def all_candidates(
    scene_input: SceneInput, settings: PlannerSettings, hand_only: bool = True
) -> GraspList:
    """Every candidate the planner's pipeline keeps on the scene, unscored (score 0.5)."""
    from stair_grasp.grasp_planner.pipeline import Planner

    planner = Planner(settings, scorer=ConstantScorer())
    return planner.plan(scene_input, hand_only=hand_only, top_k=settings.max_candidates)


def training_planner_settings(seed: int) -> PlannerSettings:
    """The planner's defaults with more grasp points and orientations: more candidates to label
    per scene (thin objects flat on the table leave few that do not touch it)."""
    base = PlannerSettings()
    return replace(
        base,
        seed=seed,
        max_candidates=3000,
        points=replace(base.points, count=100),
        orientations=replace(base.orientations, per_point=30),
    )


@dataclass(frozen=True)
class SceneLabels:
    """What one training scene gave: features (G, 19), labels (G,), lift outcomes, timings."""

    seed: int
    kind: str
    features: np.ndarray
    labels: np.ndarray
    reasons: tuple[str, ...]
    candidates: int
    seconds: dict[str, float] = field(default_factory=dict)


def label_scene(seed: int, clutter: bool, classes: Sequence[str], grasps: int) -> SceneLabels:
    """Make, perceive and plan on one scene; lift-test up to `grasps` random candidates."""
    from stair_grasp.simulator.lift import LiftTester

    clock = {"start": time.perf_counter()}
    scene = make_scene(seed, clutter, classes)
    (cloud,) = perceive(scene, seed)
    clock["perceived"] = time.perf_counter()
    try:
        found = all_candidates(cloud, training_planner_settings(seed)).grasps
    except (PlannerError, ValueError) as exc:  # a planner bug costs this scene, not the run
        log.warning("scene %d: the planner failed, no labels from it: %s", seed, exc)
        found = []
    clock["planned"] = time.perf_counter()
    rng = np.random.default_rng(seed)
    chosen = [found[i] for i in np.sort(rng.permutation(len(found))[:grasps])]
    tester = LiftTester(scene)
    results = [tester.trial(palm_matrix(g), g.spread, g.preshape) for g in chosen]
    clock["lifted"] = time.perf_counter()
    steps = list(clock.values())
    names = ("perceive", "plan", "lift")
    return SceneLabels(
        seed=seed,
        kind="clutter" if clutter else "single",
        features=features_of(chosen),
        labels=np.array([r.success for r in results], dtype=int),
        reasons=tuple(r.reason for r in results),
        candidates=len(found),
        seconds={n: b - a for n, a, b in zip(names, steps, steps[1:], strict=False)},
    )


def _label_job(job: tuple[int, bool, tuple[str, ...], int]) -> SceneLabels:
    logging.basicConfig(level=logging.WARNING)
    return label_scene(*job)


def run_scenes(
    jobs: Sequence[tuple[Any, ...]], worker: Callable[..., Any], workers: int
) -> list[Any]:
    """worker(job) for every job, over `workers` spawned processes (in order), logging progress."""
    t0, out = time.perf_counter(), []
    results: Iterator[Any]
    with contextlib.ExitStack() as stack:
        if workers <= 1 or len(jobs) < 2:
            results = map(worker, jobs)
        else:
            context = multiprocessing.get_context("spawn")
            pool = stack.enter_context(
                ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context)
            )
            results = pool.map(worker, jobs)
        for k, result in enumerate(results, 1):
            out.append(result)
            log.info("scene %d of %d done (%.0f s)", k, len(jobs), time.perf_counter() - t0)
    return out


@dataclass(frozen=True)
class LabelledSet:
    """Features X (n, 19), labels y (n,), each row's scene seed (n,) and lift outcome (n,)."""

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
    def load(cls, path: str | Path) -> LabelledSet:
        """Read a set written by save; ValueError if unreadable or of another feature schema."""
        try:
            with np.load(path, allow_pickle=False) as f:
                if str(f["schema"]) != FEATURE_SCHEMA_HASH:
                    raise ValueError(f"{path}: features of another schema ({f['schema']})")
                return cls(f["X"], f["y"].astype(int), f["groups"], f["reasons"])
        except (OSError, KeyError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a labelled set: {exc}") from None


def _classes(settings: TrainingSettings) -> tuple[str, ...]:
    from stair_grasp.simulator.objects import TRAIN_CLASSES

    return tuple(settings.classes or TRAIN_CLASSES)


def generate(settings: TrainingSettings) -> tuple[LabelledSet, list[SceneLabels]]:
    """Label candidates on settings.scenes simulated scenes of the training classes."""
    classes = _classes(settings)
    n_clutter = round(settings.scenes * settings.clutter_fraction)
    jobs = [
        (
            TRAIN_SEED_BASE + settings.seed * 1000 + k,
            k < n_clutter,
            tuple(classes),
            settings.grasps_per_scene,
        )
        for k in range(settings.scenes)
    ]
    scenes = run_scenes(jobs, _label_job, settings.workers)
    X = np.concatenate([s.features for s in scenes]).reshape(-1, len(FEATURE_NAMES))
    y = np.concatenate([s.labels for s in scenes]).astype(int)
    groups = np.concatenate([np.full(len(s.labels), s.seed) for s in scenes])
    reasons = np.array([r for s in scenes for r in s.reasons], dtype=str)
    return LabelledSet(X, y, groups, reasons), scenes


def balanced(data: LabelledSet, seed: int) -> LabelledSet:
    """As many failures as successes: the larger class is subsampled at random."""
    rng = np.random.default_rng(seed)
    pos, neg = np.flatnonzero(data.y == 1), np.flatnonzero(data.y == 0)
    n = min(len(pos), len(neg))
    keep = np.sort(np.concatenate([rng.permutation(pos)[:n], rng.permutation(neg)[:n]]))
    return LabelledSet(data.X[keep], data.y[keep], data.groups[keep], data.reasons[keep])


def compare(data: LabelledSet, names: Sequence[str], folds: int, seed: int) -> dict[str, Any]:
    """Per classifier: k-fold CV accuracy and ROC-AUC (mean, std), shuffled stratified folds as
    the paper, and folds that keep each scene's candidates together (a harder, fairer split)."""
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


def fit_best(data: LabelledSet, comparison: dict[str, Any], seed: int) -> tuple[str, Pipeline]:
    """The classifier with the best stratified CV ROC-AUC, fitted on the whole set."""
    best = max(comparison, key=lambda n: comparison[n]["stratified"]["roc_auc"][0])
    model = clone(make_classifier(best, seed)).fit(data.X, data.y)
    return best, model


def train(
    settings: TrainingSettings, raw: LabelledSet | None = None
) -> tuple[GraspClassifier, dict[str, Any], LabelledSet]:
    """`stair-grasp train` but writing the file: the model, its report and the labelled set
    (generated unless given)."""
    t0 = time.perf_counter()
    if raw is None:
        raw, _ = generate(settings)
    t_data = time.perf_counter() - t0
    if len(np.unique(raw.y)) < 2:
        raise ValueError(f"the lift tests gave only one outcome ({raw.y.sum()} of {len(raw.y)})")
    data = balanced(raw, settings.seed)
    folds = min(settings.folds, int(np.bincount(data.y).min()))
    comparison = compare(data, settings.classifiers, folds, settings.seed)
    best, model = fit_best(data, comparison, settings.seed)
    outcomes, counts = np.unique(raw.reasons, return_counts=True)
    report = {
        "feature_schema_hash": FEATURE_SCHEMA_HASH,
        "settings": {**asdict(settings), "classes": list(_classes(settings))},
        "scenes": len(np.unique(raw.groups)),
        "labelled": len(raw.y),
        "successes": int(raw.y.sum()),
        "balanced": len(data.y),
        "folds": folds,
        "outcomes": {str(k): int(v) for k, v in zip(outcomes, counts, strict=True)},
        "comparison": comparison,
        "chosen": best,
        "chosen_top_pick": top_pick(raw, best, settings.folds, settings.seed),
        "seconds": {"data": t_data, "total": time.perf_counter() - t0},
        "trained_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return GraspClassifier(model, report), report, raw
