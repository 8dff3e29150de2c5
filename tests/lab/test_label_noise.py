"""`stair-grasp label-noise`: a label's chance, two labellings' agreement, the ceiling."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from stair_grasp.lab import cli, label_noise
from stair_grasp.lab import scenes as lab_scenes
from stair_grasp.lab.label_noise import (
    NoiseSettings,
    agreement,
    balanced_ceiling,
    label_probability,
)
from stair_grasp.simulator.errors import SceneError


def test_the_label_is_the_majority_of_the_exact_and_the_jittered_trials() -> None:
    exact = np.array([1, 0, 1, 0, 1])
    p = np.array([0.5, 0.5, 0.0, 1.0, 0.2])
    # with two jittered trials: exact success needs one more, exact failure needs both
    expected = [1 - 0.5**2, 0.5**2, 0.0, 1.0, 1 - 0.8**2]
    np.testing.assert_allclose(label_probability(exact, p, 2), expected)
    np.testing.assert_allclose(label_probability(exact, p, 0), exact)  # the exact pose alone


def test_the_chance_matches_counting_the_votes_of_four_jittered_trials() -> None:
    rng = np.random.default_rng(0)
    exact, p = np.array([1, 0]), np.array([0.3, 0.6])
    votes = exact[:, None] + (rng.random((2, 200_000, 4)) < p[:, None, None]).sum(-1)
    np.testing.assert_allclose(label_probability(exact, p, 4), (2 * votes > 5).mean(1), atol=0.005)


def test_certain_labels_always_agree_and_coin_flips_half_the_time() -> None:
    assert agreement(np.array([0.0, 1.0, 1.0])) == 1.0
    assert agreement(np.full(4, 0.5)) == pytest.approx(0.5)
    assert agreement(np.array([0.9])) == pytest.approx(0.82)


def test_the_ceiling_is_perfect_for_certain_labels_and_chance_for_coin_flips() -> None:
    assert balanced_ceiling(np.array([0.0, 1.0, 1.0, 0.0])) == 1.0
    assert balanced_ceiling(np.full(10, 0.5)) == pytest.approx(0.5)
    # calling the first a success: it is one 90 % of the time, the second a failure 90 %
    assert balanced_ceiling(np.array([0.9, 0.1])) == pytest.approx(0.9)
    assert balanced_ceiling(np.zeros(3)) == 1.0  # no success to miss


def test_the_ceiling_matches_the_best_threshold_on_sampled_labellings() -> None:
    rng = np.random.default_rng(1)
    q = rng.beta(0.5, 0.5, 400)
    best = []
    for _ in range(300):
        y = rng.random(len(q)) < q
        order = np.argsort(-q)
        tp = np.concatenate([[0], np.cumsum(y[order])]) / y.sum()
        tn = 1 - np.concatenate([[0], np.cumsum(~y[order])]) / (~y).sum()
        best.append(((tp + tn) / 2)[np.argmax(_expected_balanced(q, order))])
    assert balanced_ceiling(q) == pytest.approx(np.mean(best), abs=0.01)


def _expected_balanced(q: np.ndarray, order: np.ndarray) -> np.ndarray:
    tp = np.concatenate([[0], np.cumsum(q[order])]) / q.sum()
    tn = 1 - np.concatenate([[0], np.cumsum(1 - q[order])]) / (1 - q).sum()
    return (tp + tn) / 2


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scenes": 0},
        {"draws": 0},
        {"perturbations": 1},
        {"clutter_fraction": 2.0},
        {"physics_draws": -1},
    ],
)
def test_bad_settings_are_refused(kwargs) -> None:
    with pytest.raises(ValueError):
        NoiseSettings(**kwargs)


def test_the_report_of_no_grasps_is_empty_and_of_certain_ones_perfect() -> None:
    empty = label_noise.summarise(np.zeros(0, dtype=bool), np.zeros(0), 2)
    assert empty["grasps"] == 0 and all(empty[k] == 0.0 for k in label_noise.RATES)
    sure = label_noise.summarise(np.array([True, False]), np.array([1.0, 0.0]), 2)
    assert sure["agreement"] == sure["ceiling"] == 1.0 and sure["uncertain_share"] == 0.0
    assert sure["label_success_rate"] == sure["exact_success_rate"] == 0.5


def test_a_grasp_that_lifts_in_one_world_only_is_a_coin_toss() -> None:
    """Worlds of re-drawn physics: q is the mean over them."""
    report = label_noise.summarise(np.array([[True, False]]), np.array([[1.0, 0.0]]), 2)
    assert report["label_success_rate"] == report["exact_success_rate"] == 0.5
    assert report["agreement"] == 0.5 and report["uncertain_share"] == 1.0


def test_a_scene_that_cannot_be_laid_costs_that_scene(monkeypatch, caplog) -> None:
    def no_scene(*args: object, **kwargs: object) -> None:
        raise SceneError("the object rolled off")

    monkeypatch.setattr(lab_scenes.scenes, "single_object_scene", no_scene)
    exact, share = label_noise.lift_scene(45_000, False, grasps=3, draws=2)
    assert len(exact) == len(share) == 0 and "rolled off" in caplog.text


def test_a_simulated_scene_is_measured_and_reported() -> None:
    settings = NoiseSettings(
        scenes=1, grasps_per_scene=2, draws=2, clutter_fraction=0.0, physics_draws=1, workers=1
    )
    report = label_noise.measure(settings)
    assert report["scenes"] == 1 and report["grasps"] == 2 and report["physics_draws"] == 1
    for key in label_noise.RATES:
        assert 0.0 <= report[key] <= 1.0
    assert report["agreement"] >= 0.5 and report["ceiling"] >= 0.5
    text = cli.format_label_noise(report)
    assert "Two labellings agree" in text and "1 worlds of re-drawn mass" in text


def test_label_noise_is_on_the_command_line_and_refuses_bad_settings(capsys) -> None:
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["label-noise", "--scenes", "3", "--perturbations", "3"])
    assert args.func is cli.cmd_label_noise and args.scenes == 3
    assert args.func(args) == cli.EXIT_FAILED
    assert "even number" in capsys.readouterr().err
