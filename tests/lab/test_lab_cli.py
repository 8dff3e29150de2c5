"""`stair-grasp train` and `eval`: registered by the laboratory, run from a saved labelled set."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from stair_grasp.deploy.cli import build_parser
from stair_grasp.grasp_planner import cli as planner_cli
from stair_grasp.grasp_planner.classifier import GraspClassifier
from stair_grasp.grasp_planner.features import FEATURE_NAMES
from stair_grasp.grasp_planner.training import LabelledSet
from stair_grasp.lab import cli
from stair_grasp.lab.evaluation import INPUTS

N_FEATURES = len(FEATURE_NAMES)


def test_train_and_eval_are_registered_on_the_command_line() -> None:
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["train", "--scenes", "3", "--output", "x.skops"])
    assert args.func is cli.cmd_train and args.scenes == 3
    args = parser.parse_args(["eval", "--trials", "2", "--json"])
    assert args.func is cli.cmd_eval and args.trials == 2 and args.json
    assert args.inputs == "bundle"
    for inputs in INPUTS:  # every input the evaluation knows
        assert parser.parse_args(["eval", "--input", inputs]).inputs == inputs
    with pytest.raises(SystemExit):
        parser.parse_args(["eval", "--input", "ply"])


def test_the_stair_grasp_command_has_them_from_the_lab_not_the_planner() -> None:
    args = build_parser().parse_args(["train", "--folds", "4"])
    assert args.func is cli.cmd_train and args.folds == 4
    assert build_parser().parse_args(["eval"]).func is cli.cmd_eval
    parser = argparse.ArgumentParser()
    planner_cli.register(parser.add_subparsers())
    with pytest.raises(SystemExit):
        parser.parse_args(["train"])


def test_train_from_saved_data_writes_the_model(tmp_path, capsys) -> None:
    rng = np.random.default_rng(0)
    y = (rng.random(120) < 0.4).astype(int)
    X = rng.normal(size=(120, N_FEATURES))
    X[:, 0] += 3.0 * y
    LabelledSet(X, y, np.arange(120) // 6, np.where(y == 1, "lifted", "dropped")).save(
        tmp_path / "d.npz"
    )
    out = tmp_path / "m.skops"
    argv = ["train", "--from-data", str(tmp_path / "d.npz"), "--output", str(out)]
    args = build_parser().parse_args([*argv, "--folds", "3", "--classifiers", "logistic"])
    assert args.func(args) == cli.EXIT_OK
    text = capsys.readouterr().out
    assert "paper: 85%" in text and "logistic" in text and "* chosen" in text
    assert GraspClassifier.load(out).report["chosen"] == "logistic"
    args = build_parser().parse_args([*argv, "--json", "--folds", "3", "--classifiers", "logistic"])
    assert args.func(args) == cli.EXIT_OK
    assert json.loads(capsys.readouterr().out)["labelled"] == 120


def test_train_takes_several_saved_sets_of_other_scenes(tmp_path, capsys) -> None:
    rng = np.random.default_rng(1)
    for name, first_scene in (("a", 0), ("b", 20), ("c", 25)):
        y = (rng.random(60) < 0.4).astype(int)
        X = rng.normal(size=(60, N_FEATURES)) + 3.0 * y[:, None]
        groups = first_scene + np.arange(60) // 6
        LabelledSet(X, y, groups, np.where(y == 1, "lifted", "dropped")).save(
            tmp_path / f"{name}.npz"
        )
    argv = ["train", "--folds", "3", "--classifiers", "logistic", "--json"]
    out = ["--output", str(tmp_path / "m.skops")]
    args = build_parser().parse_args(
        [*argv, *out, "--from-data", *(str(tmp_path / f"{n}.npz") for n in "ab")]
    )
    assert args.func(args) == cli.EXIT_OK
    assert json.loads(capsys.readouterr().out)["labelled"] == 120
    args = build_parser().parse_args(
        [*argv, *out, "--from-data", *(str(tmp_path / f"{n}.npz") for n in "bc")]
    )
    assert args.func(args) == cli.EXIT_FAILED
    assert "scenes [25, 26, 27, 28, 29] are in an earlier set too" in capsys.readouterr().err


def test_unusable_input_is_a_clear_failure(tmp_path, capsys) -> None:
    args = build_parser().parse_args(["train", "--from-data", str(tmp_path / "none.npz")])
    assert args.func(args) == cli.EXIT_FAILED
    assert "not a labelled set" in capsys.readouterr().err
    args = build_parser().parse_args(["eval", "--trials", "0"])
    assert args.func(args) == cli.EXIT_FAILED
    assert "trials" in capsys.readouterr().err
