"""Evaluation: Wilson intervals, the summary beside the paper, one real scene's trials."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from stair_grasp.grasp_planner.classifier import GraspClassifier
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.scene_input import SceneInput
from stair_grasp.lab import evaluation
from stair_grasp.lab import scenes as lab_scenes
from stair_grasp.lab.evaluation import EvalSettings, Trial
from stair_grasp.schemas import CameraView
from stair_grasp.simulator.errors import SceneError

N_FEATURES = len(FEATURE_NAMES)


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        (0, 10, 0.0, 0.2775),
        (10, 10, 0.7225, 1.0),
        (5, 10, 0.2366, 0.7634),
        (76, 100, 0.6677, 0.8330),
    ],
)
def test_wilson_intervals_match_the_textbook(k: int, n: int, lo: float, hi: float) -> None:
    assert evaluation.wilson(k, n) == pytest.approx((lo, hi), abs=1e-4)


def test_no_trials_know_nothing() -> None:
    assert evaluation.wilson(0, 0) == (0.0, 1.0)


def _trial(kind: str, mine: bool, rand: bool, seed: int = 1, cls: str = "mug") -> Trial:
    return Trial(seed, kind, (f"{cls}_0",), 10, mine, "lifted" if mine else "dropped", 0.8, rand,
                 "lifted" if rand else "dropped", (cls,))  # fmt: skip


def test_the_summary_counts_planner_and_baseline_per_kind() -> None:
    trials = [_trial("single", True, False)] * 9 + [_trial("single", False, True, 2, "marker")]
    trials += [_trial("clutter", True, True, seed=3)] * 4
    s = evaluation.summarise(trials)
    assert s["single"]["planner"]["rate"] == 0.9 and s["single"]["random"]["rate"] == 0.1
    assert s["single"]["scenes"] == 2 and s["clutter"]["planner"]["trials"] == 4
    assert s["single"]["planner"]["ci95"] == pytest.approx(list(evaluation.wilson(9, 10)))
    assert s["single"]["planner_outcomes"] == {"lifted": 9, "dropped": 1}
    assert list(s["single"]["by_class"]) == ["marker", "mug"]  # the worst first
    assert s["single"]["by_class"]["mug"]["successes"] == 9 and "by_class" not in s["clutter"]
    text = evaluation.format_report({"summary": s})
    assert "76%" in text and "75%" in text and "GPD" in text and "90.0%" in text
    assert "single objects by class: marker 0/1, mug 9/9" in text


@pytest.mark.parametrize(
    "kwargs", [{"trials": 0}, {"single_scenes": 0, "clutter_scenes": 0}, {"workers": 0}]
)
def test_bad_eval_settings_are_refused(kwargs) -> None:
    with pytest.raises(ValueError):
        EvalSettings(**kwargs)


def test_training_classes_cannot_be_evaluation_classes() -> None:
    with pytest.raises(ValueError, match="training classes"):
        evaluation.evaluate(EvalSettings(classes=("mug", "plate"), single_scenes=1))


def test_one_scenes_trials_run_the_planner_and_the_baseline(tmp_path) -> None:
    # a stand-in model that prefers more contact: the real chain around it is what is tested
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, N_FEATURES))
    model = GraspClassifier(LogisticRegression().fit(X, (X[:, 0] > 0).astype(int)))
    path = model.save(tmp_path / "m.skops")
    trials = evaluation.evaluate_scene(50_001, False, ("box",), trials=1, model=str(path))
    assert len(trials) == 1
    (t,) = trials
    assert t.kind == "single" and t.objects[0].startswith("box")
    assert t.planner_success == (t.planner_reason == "lifted")
    assert t.random_success == (t.random_reason == "lifted")


def test_a_planner_failure_fails_its_trial_not_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    from stair_grasp.grasp_planner import pipeline

    def broken(self, *args, **kwargs):
        raise ValueError("cannot reshape array of size 0")

    monkeypatch.setattr(pipeline.Planner, "plan", broken)
    (t,) = evaluation.evaluate_scene(50_001, False, ("box",), trials=1, model=None)
    assert t.planner_reason == "planner_error" and not t.planner_success


def test_the_planner_can_be_given_less_than_the_whole_bundle() -> None:
    view = CameraView(name="tof", K=np.eye(3), T_base_cam=np.eye(4), depth=np.ones((2, 2)))
    scene = SceneInput(
        points=np.zeros((3, 3)),
        viewpoints=np.ones((1, 3)),
        views=(view,),
        table_plane=np.array([0.0, 0.0, 1.0, 0.1]),
    )
    assert evaluation.given(scene, "bundle") is scene
    cloud = evaluation.given(scene, "cloud")
    assert cloud.views == () and len(cloud.viewpoints) == 1 and cloud.table_plane is not None
    points = evaluation.given(scene, "points")
    assert points.views == () and len(points.viewpoints) == 0 and points.table_plane is None
    np.testing.assert_array_equal(points.points, scene.points)
    with pytest.raises(ValueError, match="inputs must be one of"):
        EvalSettings(inputs="ply")


def test_a_scene_that_cannot_be_laid_is_left_out_and_said(monkeypatch: pytest.MonkeyPatch) -> None:
    def unlaid(seed: int, **kwargs: object) -> None:
        raise SceneError(f"seed {seed}: no clutter of 6+ objects stayed in place")

    monkeypatch.setattr(lab_scenes.scenes, "clutter_scene", unlaid)
    assert evaluation.evaluate_scene(50_001, True, ("box",), trials=1, model=None) == []
    result = evaluation.evaluate(
        EvalSettings(single_scenes=0, clutter_scenes=1, trials=1, classes=("box",), workers=1)
    )
    assert result["unlaid"] == [50_000] and result["trials"] == []
    assert "could not be laid, left out: 50000" in evaluation.format_report(result)
