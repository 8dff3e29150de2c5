"""The laboratory's training: settings, `train` on a given set, one really labelled scene."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.grasp_planner.classifier import GraspClassifier
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.training import LabelledSet
from stair_grasp.lab import scenes as lab_scenes
from stair_grasp.lab import training
from stair_grasp.lab.training import DEFAULT_CLASSES, TrainingSettings
from stair_grasp.simulator.errors import SceneError
from stair_grasp.simulator.lift import LiftResult

N_FEATURES = len(FEATURE_NAMES)


def labelled(n: int = 160, seed: int = 0) -> LabelledSet:
    """Lift labels that the first feature separates (successes had more contact)."""
    rng = np.random.default_rng(seed)
    y = (rng.random(n) < 0.3).astype(int)
    X = rng.normal(size=(n, N_FEATURES))
    X[:, 0] += 3.0 * y
    return LabelledSet(X, y, np.arange(n) // 8, np.where(y == 1, "lifted", "dropped"))


def test_train_on_a_given_set_reports_its_settings_and_time(tmp_path) -> None:
    data = labelled()
    settings = TrainingSettings(folds=3, classifiers=("logistic",), workers=1)
    model, report, raw = training.train(settings, data)
    assert raw is data and report is model.report and report["chosen"] == "logistic"
    assert report["settings"]["classes"] == list(DEFAULT_CLASSES)
    assert report["settings"]["folds"] == 3 and report["seconds"]["total"] >= 0.0
    assert report["labelled"] == len(data.y) and report["trained_at"].endswith("Z")
    loaded = GraspClassifier.load(model.save(tmp_path / "m.skops"))
    assert loaded.report["settings"]["classes"] == list(DEFAULT_CLASSES)


def test_one_outcome_only_is_a_clear_error() -> None:
    data = labelled()
    data = LabelledSet(data.X, np.zeros_like(data.y), data.groups, data.reasons)
    with pytest.raises(ValueError, match="only one outcome"):
        training.train(TrainingSettings(workers=1), data)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scenes": 0},
        {"folds": 1},
        {"clutter_fraction": 1.5},
        {"classifiers": ("tree",)},
        {"perturbations": -2},
        {"perturbations": 3},
        {"mining_scenes": -1},
        {"mining_top": 0},
    ],
)
def test_bad_training_settings_are_refused(kwargs) -> None:
    with pytest.raises(ValueError):
        TrainingSettings(**kwargs)


def test_given_classes_replace_the_training_classes() -> None:
    assert TrainingSettings(classes=("block",)).object_classes == ("block",)
    assert TrainingSettings().object_classes == tuple(DEFAULT_CLASSES)


def test_a_simulated_scene_gives_lift_labels_for_planner_candidates() -> None:
    # a real chain: simulator scene and cameras, perception, the planner's candidates, lift tests
    labels = training.label_scene(10_004, clutter=False, classes=("block",), grasps=4)
    assert labels.features.shape == (len(labels.labels), N_FEATURES) and 0 < len(labels.labels) <= 4
    assert labels.candidates >= len(labels.labels)
    assert set(labels.reasons) <= {
        "lifted",
        "dropped",
        "nothing_grasped",
        "collision_at_pose",
        "collision_at_approach",
    }
    assert list(labels.labels) == [r == "lifted" for r in labels.reasons]
    assert set(labels.seconds) == {"perceive", "plan", "lift"}


def test_a_mining_scene_labels_the_rankers_first_choices_in_its_order() -> None:
    # the real chain again, the candidates now chosen by the packaged model as the product ranks
    ranker = GraspClassifier.load(None)
    labels = training.label_scene(30_004, False, ("block",), grasps=3, ranker=ranker)
    assert 0 < len(labels.labels) <= 3 and labels.candidates >= len(labels.labels)
    # as the planner offers them (grasp_planner.ranking): of its best-scored, the deepest first
    depth = labels.features[:, FEATURE_NAMES.index("grasp_depth")]
    assert np.all(np.diff(depth[depth > 0]) >= 0)


def test_mining_adds_the_first_fits_top_choices_and_learns_again(monkeypatch) -> None:
    data, hard = labelled(), labelled(40, seed=1)
    rankers = []

    def mined(settings, ranker=None):
        rankers.append(ranker)
        scene = training.SceneLabels(30_000, "single", hard.X[:3], np.array([1, 0, 1]), (), 9)
        return hard, [scene]

    monkeypatch.setattr(training, "generate", mined)
    settings = TrainingSettings(folds=3, classifiers=("logistic",), workers=1, mining_scenes=1)
    model, report, raw = training.train(settings, data)
    assert len(rankers) == 1 and isinstance(rankers[0], GraspClassifier)
    assert rankers[0] is not model and report["labelled"] == len(data.y) + len(hard.y)
    assert np.array_equal(raw.X, np.concatenate([data.X, hard.X]))
    assert report["mining"]["first_fit_top1_success"] == 1.0
    assert report["mining"]["first_fit_top_success"] == pytest.approx(2 / 3)
    assert report["mining"]["labelled"] == 3 and report["mining"]["seconds"] >= 0.0


def test_a_perturbed_pose_is_a_small_rigid_move() -> None:
    palm = np.eye(4)
    palm[:3, 3] = (0.5, 0.1, 0.2)
    moves = [training.perturbed(palm, np.random.default_rng(k)) for k in range(200)]
    shifts = np.array([m[:3, 3] - palm[:3, 3] for m in moves])
    angles = np.array([np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1)) for m in moves])
    assert all(np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3)) for m in moves)
    assert np.std(shifts) == pytest.approx(training.PERTURB_SHIFT, rel=0.15)
    assert 0.0 < np.median(angles) < 2 * training.PERTURB_TILT
    assert np.array_equal(moves[0], training.perturbed(palm, np.random.default_rng(0)))


def test_perturbed_labels_are_the_majority_of_the_trials(monkeypatch) -> None:
    """With two jittered trials per grasp, a grasp that lifts once in three is a failure even
    where its exact pose lifted, and one that lifts twice is a success where it did not."""
    outcomes = iter([True, False, False, False, True, True])

    class Tester:
        def __init__(self, scene) -> None:
            pass

        def trial(self, palm, spread, preshape, descent=0.0):
            ok = next(outcomes)
            return LiftResult(ok, "lifted" if ok else "dropped")

    monkeypatch.setattr(training, "LiftTester", Tester)
    labels = training.label_scene(
        10_004, clutter=False, classes=("block",), grasps=2, perturbations=2
    )
    assert list(labels.labels) == [0, 1]
    assert labels.reasons == ("lifted", "dropped")


def test_a_scene_that_cannot_be_laid_costs_that_scene_not_the_run(monkeypatch, caplog) -> None:
    def no_scene(seed, **kwargs):
        raise SceneError(f"scene {seed}: every object left the workspace as it settled")

    monkeypatch.setattr(lab_scenes.scenes, "clutter_scene", no_scene)
    labels = training.label_scene(10_004, clutter=True, classes=("block",), grasps=4)
    assert labels.features.shape == (0, N_FEATURES) and len(labels.labels) == 0
    assert labels.kind == "clutter" and labels.candidates == 0
    assert "cannot be laid, left out" in caplog.text
