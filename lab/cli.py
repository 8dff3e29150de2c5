"""`stair-grasp train`, `eval` and `label-noise`: the laboratory's learning and evaluation tools.

Only argparse at the top: training, the simulator and perception load when a command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any, TypeVar

EXIT_OK, EXIT_FAILED = 0, 2

T = TypeVar("T")


def register(subparsers: Any) -> None:
    """Add `train`, `eval` and `label-noise` to the `stair-grasp` command tree."""
    from stair_grasp.common import runtime

    train = subparsers.add_parser(
        "train",
        help="label simulated grasps with the lift tester, compare classifiers, write a model",
        description=(
            "Make scenes of the training classes (plates, bowls, blocks and procedural random "
            "objects) in the simulator, perceive them, plan hand-only candidates, label a "
            "sample of them with the floating-hand lift test (--perturbations: by the majority "
            "of jittered trials), balance the set, compare classifiers by k-fold "
            "cross-validation (accuracy, ROC-AUC) and write the best as a model file "
            "(--mining-scenes: after adding the first fit's own top-ranked candidates on more "
            "scenes, labelled the same way). --primitive pinch labels pinch candidates instead "
            "(the palm moving on while the fingers close) and writes the pinch classifier."
        ),
    )
    train.add_argument("--output", type=Path, default=Path("grasp_model.skops"), metavar="PATH",
                       help="model file to write (grasp_model.skops)")  # fmt: skip
    train.add_argument("--scenes", type=int, default=48, help="training scenes (48)")
    train.add_argument(
        "--grasps-per-scene", type=int, default=50, help="candidates lift-tested per scene (50)"
    )
    train.add_argument(
        "--perturbations",
        type=int,
        default=0,
        metavar="K",
        help="also try each grasp K times "
        "from a jittered pose and label it by the majority (even K; 0: the exact pose only)",
    )
    train.add_argument(
        "--mining-scenes",
        type=int,
        default=0,
        metavar="M",
        help="then on M more scenes, label the first fit's own top-ranked candidates and learn "
        "again (hard examples; 0: none)",
    )
    train.add_argument("--mining-top", type=int, default=10, metavar="K",
                       help="top-ranked candidates labelled per mining scene (10)")  # fmt: skip
    train.add_argument(
        "--clutter-fraction", type=float, default=0.25, help="share of clutter scenes (0.25)"
    )
    train.add_argument("--folds", type=int, default=10, help="cross-validation folds (10)")
    train.add_argument(
        "--classifiers",
        default="",
        help="comma-separated, among logistic, svm, kernel_logistic, boosting, forest (all)",
    )
    train.add_argument("--classes", default="", help="comma-separated object classes "
                       "(default: plate,bowl,block,procedural)")  # fmt: skip
    train.add_argument("--workers", type=int, default=2, help="worker processes (2)")
    train.add_argument("--seed", type=int, default=0, help="random seed (0)")
    train.add_argument("--save-data", type=Path, default=None, metavar="NPZ",
                       help="also write the labelled set (plain .npz)")  # fmt: skip
    train.add_argument("--from-data", type=Path, nargs="+", default=None, metavar="NPZ",
                       help="train on saved labelled sets (their rows together) instead of "
                       "simulating")  # fmt: skip
    # the choices are grasp_planner.classifier.PRIMITIVES, not imported here: it loads skops
    train.add_argument("--primitive", choices=("held", "pinch"), default="held",
                       help="the grasps labelled: held palms (the contract's) or pinches "
                       "(held)")  # fmt: skip
    train.add_argument("--json", action="store_true", help="print the training report as JSON")
    train.set_defaults(func=cmd_train)

    ev = subparsers.add_parser(
        "eval",
        help="lift-test the planner's grasps on novel objects and clutter in simulation",
        description=(
            "Floating-hand lift tests on simulated scenes of classes not used in training, "
            "single objects and clutter, several trials per scene: success with Wilson 95% "
            "intervals beside a random-grasp baseline and the paper's numbers, and single "
            "objects by class. With "
            "--full-system: one grasp per scene through the HTTP API of the running simulated "
            "system (started here when none runs): success, time per grasp and where the "
            "failures came from."
        ),
    )
    ev.add_argument("--model", type=Path, default=None, help="model file (the packaged one)")
    ev.add_argument("--single", type=int, default=None,
                    help="single-object scenes (26; --full-system: 10)")  # fmt: skip
    ev.add_argument("--clutter", type=int, default=None,
                    help="clutter scenes (10; --full-system: 5)")  # fmt: skip
    ev.add_argument("--trials", type=int, default=4, help="trials per scene (4)")
    ev.add_argument("--classes", default="", help="comma-separated object classes (default: "
                    "the novel classes the model was not trained on)")  # fmt: skip
    ev.add_argument("--workers", type=int, default=2, help="worker processes (2)")
    ev.add_argument("--seed", type=int, default=0, help="random seed (0)")
    ev.add_argument("--json", action="store_true", help="print the results as JSON")
    ev.add_argument("--arm", action="store_true",
                    help="plan the candidates with the arm's IK and collision checks")  # fmt: skip
    # the choices are lab.evaluation.INPUTS, not imported here: it loads the simulator
    ev.add_argument("--input", dest="inputs", choices=("bundle", "cloud", "points"),
                    default="bundle", help="what the planner is given of each perceived scene: "
                    "all of it (bundle), the cloud and camera positions (cloud), or the points "
                    "alone, as a .ply holds them (points)")  # fmt: skip
    ev.add_argument("--pinches", action="store_true",
                    help="the planner offers pinch grasps too (grasp JSON version 2)")  # fmt: skip
    ev.add_argument("--full-system", action="store_true",
                    help="grasp through the HTTP API of the running simulated system")  # fmt: skip
    ev.add_argument("--after", choices=("place", "hold"), default="hold",
                    help="--full-system: what follows a verified lift (hold)")  # fmt: skip
    ev.add_argument("--attempts", type=int,
                    help="--full-system: tries per job (default: the API's)")  # fmt: skip
    ev.add_argument("--job-timeout", type=float, default=900.0,
                    help="--full-system: seconds before a job is canceled (900)")  # fmt: skip
    runtime.add_client_args(ev)
    ev.set_defaults(func=cmd_eval)

    noise = subparsers.add_parser(
        "label-noise",
        help="measure how repeatable train's lift-test label is (the accuracy it allows)",
        description=(
            "Lift-test random candidates of training-class scenes at their pose and at --draws "
            "poses jittered as train jitters them; report how often two independent labellings "
            "(the majority of 1 + --perturbations trials) agree, and the balanced accuracy of "
            "the best classifier that knew each grasp's chance of lifting (the ceiling of "
            "train's cross-validated accuracy)."
        ),
    )
    noise.add_argument("--scenes", type=int, default=40, help="scenes (40)")
    noise.add_argument("--grasps-per-scene", type=int, default=30, help="grasps per scene (30)")
    noise.add_argument("--draws", type=int, default=10, help="jittered trials per grasp (10)")
    noise.add_argument(
        "--perturbations",
        type=int,
        default=2,
        help="jittered trials in train's label (2, as the packaged model)",
    )
    noise.add_argument(
        "--physics-draws",
        type=int,
        default=0,
        help="also test each scene with its objects' mass and friction drawn anew this many "
        "times (0): the ceiling of a classifier that cannot see them",
    )
    noise.add_argument("--workers", type=int, default=2, help="worker processes (2)")
    noise.add_argument("--json", action="store_true", help="print the report as JSON")
    noise.set_defaults(func=cmd_label_noise)


def _names(text: str) -> tuple[str, ...]:
    return tuple(c.strip() for c in text.split(",") if c.strip())


def _settings(cls: type[T], args: argparse.Namespace, **given: Any) -> T:
    """A settings dataclass from the parsed options of its fields' names (an option left None
    keeps the field's default), `given` overriding them."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values = {k: v for k, v in vars(args).items() if k in names and v is not None}
    return cls(**{**values, **given})


def _setup_logging() -> None:
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("stair_grasp.lab").setLevel(logging.INFO)  # progress of the long runs


def cmd_train(args: argparse.Namespace) -> int:
    import json

    from stair_grasp.grasp_planner.errors import PlannerError
    from stair_grasp.grasp_planner.training import CLASSIFIERS, LabelledSet
    from stair_grasp.lab.training import TrainingSettings, train

    _setup_logging()
    try:
        settings = _settings(
            TrainingSettings,
            args,
            classifiers=_names(args.classifiers) or tuple(CLASSIFIERS),
            classes=_names(args.classes),
        )
        given = None if args.from_data is None else LabelledSet.load_all(args.from_data)
        model, report, data = train(settings, given)
        path = model.save(args.output)
        if args.save_data is not None:
            data.save(args.save_data)
    except (ValueError, PlannerError, OSError) as exc:
        print(f"stair-grasp train: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_training(report))
    print(f"wrote {path}", file=sys.stderr)
    return EXIT_OK


def format_training(report: dict[str, Any]) -> str:
    """The classifier comparison as a table a person reads."""
    from stair_grasp.grasp_planner.training import PREDICT_BUDGET_MS

    lines = [
        f"{report['scenes']} scenes, {report['labelled']} lift tests, "
        f"{report['successes']} held; balanced set {report['balanced']}; "
        f"{report['folds']}-fold CV (paper: 85% accuracy, 10-fold, 300 grasps)",
        f"{'classifier':<15} {'accuracy':>16} {'ROC-AUC':>16}   by scene: {'accuracy':>16} "
        f"{'ROC-AUC':>16} {'ms/1000':>8}",
    ]
    for name, row in report["comparison"].items():
        cells = [
            f"{row[split][m][0]:.3f} ± {row[split][m][1]:.3f}"
            for split in ("stratified", "by_scene")
            for m in ("accuracy", "roc_auc")
        ]
        mark = " *" if name == report["chosen"] else ""
        ms = row.get("predict_ms_per_1000", float("nan"))
        lines.append(
            f"{name:<15} {cells[0]:>16} {cells[1]:>16}   {'':9} {cells[2]:>16} {cells[3]:>16}"
            f" {ms:>8.1f}{mark}"
        )
    lines.append(
        f"* chosen (the best ROC-AUC predicting 1000 candidates within "
        f"{PREDICT_BUDGET_MS:.0f} ms); outcomes: {report['outcomes']}"
    )
    pick = report.get("chosen_top_pick") or {}
    if pick:
        lines.append(
            f"chosen, scenes held out: its first-ranked candidate held in "
            f"{pick['top1_success']:.0%} of scenes; a random candidate in "
            f"{pick['random_success']:.0%}"
        )
    mined = report.get("mining") or {}
    if mined:
        lines.append(
            f"mining: {mined['labelled']} of the first fit's top candidates on {mined['scenes']} "
            f"new scenes added; its first-ranked held in {mined['first_fit_top1_success']:.0%} "
            f"of them, its top ones in {mined['first_fit_top_success']:.0%}"
        )
    lines.append(f"took {report['seconds']['total']:.0f} s")
    return "\n".join(lines)


def cmd_label_noise(args: argparse.Namespace) -> int:
    import json

    from stair_grasp.lab.label_noise import NoiseSettings, measure

    _setup_logging()
    try:
        settings = _settings(NoiseSettings, args)
    except ValueError as exc:
        print(f"stair-grasp label-noise: {exc}", file=sys.stderr)
        return EXIT_FAILED
    report = measure(settings)
    print(json.dumps(report, indent=2) if args.json else format_label_noise(report))
    return EXIT_OK


def format_label_noise(report: dict[str, Any]) -> str:
    """The label-noise report as sentences a person reads."""
    worlds = report.get("physics_draws", 0)
    physics = f", each also in {worlds} worlds of re-drawn mass and friction" if worlds else ""
    return (
        f"{report['grasps']} grasps on {report['scenes']} training-class scenes{physics}: "
        f"{100 * report['exact_success_rate']:.1f} % lift at their pose, "
        f"{100 * report['label_success_rate']:.1f} % labelled successes on average, "
        f"{100 * report['uncertain_share']:.1f} % lift at some jittered poses and not others.\n"
        f"Two labellings agree on {100 * report['agreement']:.1f} % of grasps; the best "
        f"classifier that knew each grasp's chance would score {100 * report['ceiling']:.1f} % "
        "balanced accuracy against one labelling."
    )


def cmd_eval(args: argparse.Namespace) -> int:
    import json

    from stair_grasp.grasp_planner.errors import PlannerError
    from stair_grasp.lab.evaluation import EvalSettings, evaluate, format_report

    if args.full_system:
        return cmd_eval_full_system(args)
    _setup_logging()
    try:
        settings = _settings(
            EvalSettings,
            args,
            single_scenes=26 if args.single is None else args.single,
            clutter_scenes=10 if args.clutter is None else args.clutter,
            classes=_names(args.classes),
            model=None if args.model is None else str(args.model),
        )
        result = evaluate(settings)
    except (ValueError, PlannerError) as exc:
        print(f"stair-grasp eval: {exc}", file=sys.stderr)
        return EXIT_FAILED
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return EXIT_OK


def cmd_eval_full_system(args: argparse.Namespace) -> int:
    """`eval --full-system`: against the running instance of --data-dir, or one started here."""
    import json

    import httpx

    from stair_grasp.api.auth import read_token
    from stair_grasp.api.cli import instance
    from stair_grasp.api.errors import SettingsError
    from stair_grasp.common import runtime
    from stair_grasp.common.bus import BusError
    from stair_grasp.lab.full_system import (
        FullSystemSettings,
        format_outcome,
        format_report,
        run_full_system,
    )

    _setup_logging()
    try:
        settings = _settings(FullSystemSettings, args, classes=_names(args.classes))
        with instance(args, command="eval"):
            token = read_token(runtime.data_dir(args) / "token")
            result = run_full_system(
                settings,
                runtime.bus_config(args),
                runtime.http_url(args),
                token,
                on_outcome=lambda o: print(format_outcome(o), file=sys.stderr, flush=True),
            )
    except (RuntimeError, TimeoutError, ValueError, SettingsError, BusError, httpx.HTTPError) as e:
        print(f"stair-grasp eval: {e}", file=sys.stderr)
        return EXIT_FAILED

    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return EXIT_OK
